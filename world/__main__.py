import sys

from subcdm.world.node import main

sys.exit(main())
