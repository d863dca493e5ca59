"""``python -m ddc <verb>`` — the same as the ``ddc`` console command."""

import sys

from ddc.cli import main

sys.exit(main())
