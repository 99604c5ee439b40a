"""`python -m vsa_ros.tools.demo`: the same as `vsa_demo`."""

import sys

from vsa_ros.tools.demo.cli import main

sys.exit(main())
