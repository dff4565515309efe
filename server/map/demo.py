"""Fly one simulated HITL episode onto a map to look at it:

    python -m server.map.demo --port 55430 --steps 100 --serve-s 60

The shipped novice proposes, the scripted overseer decides, and a ``MapObserver`` on
the step loop draws it, exactly as a console sortie in auto mode would be drawn. The
rig is the simulated river's (``core.runner.rigs.sim_rig``), as every simulated flight's.
"""

from __future__ import annotations

import argparse
import contextlib
import time

from core.model.novice import load_novice
from core.overseer.scripted import ScriptedOverseer
from core.runner import Episode, ScriptedDecider, fly_episode, sim_rig
from core.sim import RiverConfig, RiverEnv
from server.map.observer import MapObserver
from server.map.scene import MapServer
from server.map.sortie_scene import FpvCamera


def add_demo_sortie(
    map_server: MapServer,
    sortie_id: int | str,
    *,
    preset: str = "medium",
    river_seed: int = 7,
    ic_seed: int = 0,
    max_steps: int = 100,
    seed: int = 0,
    fpv_max_hz: float = 5.0,
) -> tuple[Episode, MapObserver]:
    """Add a sortie for (preset, river_seed) and fly up to ``max_steps`` steps onto it."""
    env = RiverEnv(RiverConfig(preset=preset, river_seed=river_seed))
    map_server.add_sortie(sortie_id, env.river, camera=FpvCamera.from_config(env.config))
    rig = sim_rig(env, ScriptedDecider(ScriptedOverseer(seed=seed), env), ic_seed=ic_seed)
    observer = MapObserver(map_server, sortie_id, fpv_max_hz=fpv_max_hz)
    net = load_novice().net
    episode = fly_episode(rig, net, observers=[observer], seed=seed, max_steps=max_steps)
    return episode, observer


def main(argv: list[str] | None = None) -> None:
    """Serve the map with one flown episode for ``--serve-s`` seconds (Ctrl-C ends it)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--preset", default="medium")
    ap.add_argument("--river-seed", type=int, default=7)
    ap.add_argument("--ic-seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--serve-s", type=float, default=600.0)
    ap.add_argument("--focus", action="store_true", help="aim viewers at the drone's last pose")
    args = ap.parse_args(argv)
    with MapServer(args.host, args.port) as map_server:
        episode, observer = add_demo_sortie(
            map_server,
            1,
            preset=args.preset,
            river_seed=args.river_seed,
            ic_seed=args.ic_seed,
            max_steps=args.steps,
        )
        done = episode.end_reason is not None
        print(
            f"flew {episode.steps} steps ({episode.interventions} overrides, done={done}); "
            f"{observer.fpv_sent} FPV frames sent; map at {map_server.url}",
            flush=True,
        )
        if args.focus:
            map_server.focus(1)
        with contextlib.suppress(KeyboardInterrupt):
            time.sleep(args.serve_s)


if __name__ == "__main__":
    main()
