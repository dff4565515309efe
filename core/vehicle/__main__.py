"""``python -m core.vehicle``: the MAVLink vehicle simulator in the foreground (``sim_cli``)."""

from core.vehicle.sim_cli import main

raise SystemExit(main())
