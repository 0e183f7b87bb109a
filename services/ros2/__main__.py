"""`python -m services.ros2 --site FILE`: a ROS 2 robot's driver on the bus."""

import sys

from .service import main

if __name__ == "__main__":
    sys.exit(main())
