import sys

from .perf import main

sys.exit(main())
