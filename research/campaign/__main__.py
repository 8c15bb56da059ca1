import sys

from research.campaign.cli import main

sys.exit(main())
