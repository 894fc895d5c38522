# The image of the empc nodes in compose.yaml; build context: the repository root.
FROM python:3.11-slim
WORKDIR /opt/empc
COPY pyproject.toml README.md ./
COPY services ./services
COPY schemas ./schemas
COPY artefacts ./artefacts
RUN python -m venv /opt/empc/.venv && /opt/empc/.venv/bin/pip install --no-cache-dir .
ENTRYPOINT ["/opt/empc/.venv/bin/empc"]
