import sys

from subcdm.orchestrator.entry import main   # first: its signal handlers before the CLI's imports

sys.exit(main())
