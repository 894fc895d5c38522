"""``python -m services.bus [--check]``: regenerate (or check) the bus schemas in schemas/bus/."""

import sys

from services.bus.schemas import main

sys.exit(main())
