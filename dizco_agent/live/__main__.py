"""``python -m dizco_agent.live`` is ``dizco play``."""
from .cli import main

raise SystemExit(main())
