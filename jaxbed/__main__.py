"""`python -m jaxbed` is the `jaxbed` command."""

from .cli import main

raise SystemExit(main())
