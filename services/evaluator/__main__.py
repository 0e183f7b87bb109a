"""`python -m services.evaluator --run RUN_DIR`: a trained run's policy on a robot."""

import sys

from .service import main

if __name__ == "__main__":
    sys.exit(main())
