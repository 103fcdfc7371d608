import sys

from subcdm.agent.node import main

sys.exit(main())
