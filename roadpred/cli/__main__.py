"""``python -m roadpred.cli``: the ``roadpred`` command."""

from roadpred.cli import main

raise SystemExit(main())
