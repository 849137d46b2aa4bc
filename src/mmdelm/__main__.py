"""``python -m mmdelm``: the ``mmdelm`` command line (:mod:`mmdelm.cli`)."""

from mmdelm.cli import main

raise SystemExit(main())
