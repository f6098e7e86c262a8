"""``python -m wifislam`` = the ``wifislam`` command."""

from .cli import main

raise SystemExit(main())
