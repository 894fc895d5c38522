"""The runtime node: a verified artefact's controller closing a drive's speed loop over Zenoh.

- ``artefacts``   where the artefact comes from (store, HTTP, Zenoh) and its verification
- ``controller``  the controller built from law.json + runtime.json, σ saturation, input checks
- ``node``        the Zenoh node: per measurement observer, σ, look-up, command; status, swap
- ``commands``    ``empc serve runtime``, ``empc serve artefacts``, ``empc runtime swap``
"""
