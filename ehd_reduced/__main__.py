"""``python -m ehd_reduced``: see :mod:`ehd_reduced.cli`."""
from .cli import main

raise SystemExit(main())
