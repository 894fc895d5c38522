"""The synthesis service: controller specs over HTTP, compiled into versioned, verified artefacts.

A thin shell over ``services.explicit`` (the compiler) and ``services.control`` (the problem builders).
Where things are:

- ``kinds/``      one module per kind of spec (``mpqp``, ``pmsm-empsc``); add a file to add a kind
- ``pipeline``    request -> validated spec -> mp-QP -> law -> validation -> artefact bytes
- ``artefact``    what the files and the manifest hold, and what "the same content" means
- ``store``       ``<root>/<name>/<version>/``: atomic locked writes, crash recovery, verified reads
- ``jobs``        the worker-process pool, the job table and its journal
- ``api``, ``app``, ``deps``, ``models``   the FastAPI application
- ``commands``    ``empc compile``, ``empc artefacts ...``, ``empc serve synthesis``
- ``seeds``, ``rebuild``   the controllers shipped in ``artefacts/`` and their reproducible rebuild
- ``schemas``     export of the JSON Schemas into ``schemas/specs`` and ``schemas/artefact``

A runtime loads an artefact with ``ArtefactStore(root).load(name, version)``, which verifies every
hash; ``runtime.json`` says how to assemble θ and apply the outputs.
"""

# Only the store here: a runtime that loads artefacts needs it, and not FastAPI (``.app`` has create_app).
from .store import ArtefactStore, LoadedArtefact, NotFoundError, TamperedArtefactError

__all__ = ["ArtefactStore", "LoadedArtefact", "NotFoundError", "TamperedArtefactError"]
