"""``python -m rhodec_mav`` is ``rhodec-gcs``."""

import sys

from rhodec_mav.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
