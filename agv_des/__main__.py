import sys

from agv_des.cli import main

sys.exit(main())
