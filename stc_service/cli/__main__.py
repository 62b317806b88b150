"""``python -m stc_service.cli``."""

import sys

from stc_service.cli import main

sys.exit(main())
