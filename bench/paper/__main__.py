"""``python -m bench.paper``: the paper protocol's command line (bench/paper/run.py)."""

import sys

from bench.paper.run import main

sys.exit(main())
