"""``python -m benchmarks [--short] [--only SECTION] [--json PATH] [--write-docs]``."""

import sys

from benchmarks.suite import main

sys.exit(main())
