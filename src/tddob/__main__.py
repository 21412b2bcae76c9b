import sys

from tddob.cli import main

sys.exit(main())
