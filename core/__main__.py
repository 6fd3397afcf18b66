import sys

from taqs.cli.main import main

sys.exit(main())
