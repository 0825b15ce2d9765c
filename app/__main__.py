"""``python -m app``: the debugger (as ``rbcdd app``)."""

from app.main import main

raise SystemExit(main())
