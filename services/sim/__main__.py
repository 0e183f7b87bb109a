"""`python -m services.sim`: one robot's simulator on the bus."""

import sys

from .service import main

if __name__ == "__main__":
    sys.exit(main())
