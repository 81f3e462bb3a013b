"""A run in the browser: the panda's hand on its figure eight under two metrics, one replay file.

    python examples/replay.py [out.html]

The first run (N = M^-1) is drawn solid, the second (N = I) as a ghost; open the file in any browser, no
network needed.
"""

import sys
import warnings

import wbc
from wbc.sim import make_plant, run_closed_loop, write_replay


def run(stack: str) -> wbc.sim.Record:
    ctrl = wbc.load_stack(stack)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wbc.errors.FallbackWarning)
        return run_closed_loop(ctrl, make_plant("pinocchio", ctrl.robot, dt=1.0 / ctrl.rate), 8.0,
                               meta={"stack": stack})


if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else "panda_replay.html"
    path = write_replay(run("panda_eight_M-1"), wbc.load_robot("panda"), out, label="N = M^-1",
                        ghosts={"N = I": run("panda_eight_I")})
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
