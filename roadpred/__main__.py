"""``python -m roadpred COMMAND ...``: the same command line as ``roadpred`` (:func:`roadpred.cli.main`)."""

from roadpred.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
