import sys

from sitl_mock.cli import main

sys.exit(main())
