"""`python -m shared.cli …` = `srrl …` (what `srrl up` and `srrl experiment` start)."""

from . import main

raise SystemExit(main())
