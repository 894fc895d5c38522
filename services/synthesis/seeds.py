"""The controllers shipped pre-built in ``artefacts/``, compiled by the service's own code.

``empc artefacts rebuild`` compiles each into the store (a no-op when the stored version is the
same content); ``empc artefacts rebuild --check`` compiles each into a scratch store and compares
it with the shipped one.
"""

from __future__ import annotations

from typing import Any

from services.control.params import TUNED_HARMONICS, TUNED_R_WEIGHT

#: name -> (kind, spec).  Paper A's EMPSC with every parameter at the paper's value, and our tuned
#: EMPSC (services.control.params.TUNED_EMPSC: R and the PDOB's orders changed).
SEEDS: dict[str, tuple[str, dict[str, Any]]] = {
    "paper-a-empsc": ("pmsm-empsc", {}),
    "paper-a-empsc-tuned": ("pmsm-empsc", {"r_weight": TUNED_R_WEIGHT, "harmonics": list(TUNED_HARMONICS)}),
}
