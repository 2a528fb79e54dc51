import sys

from dfnet.cli.main import main

sys.exit(main())
