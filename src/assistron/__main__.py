"""``python -m assistron``: the ``assistron`` command."""

from assistron.app.cli import main

raise SystemExit(main())
