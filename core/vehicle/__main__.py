"""``python -m core.vehicle``: the MAVLink vehicle simulator in the foreground (see its module)."""

from core.vehicle.simulator import main

raise SystemExit(main())
