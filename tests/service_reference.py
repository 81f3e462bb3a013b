"""The in-process reference of the service tests, run as a script in a process of its own with
proxsuite's portable build (the build ``wbc serve`` uses; see ``wbc.qp.backends.use_portable_proxsuite``):

    python tests/service_reference.py SPEC.json OUT.npz

``SPEC``: ``{"stack": name, "states": NPZ with q, qd, t, "operations": {"k": [op, fields]}}``. For
each state ``k`` in order it applies the operation scheduled at ``k`` (through the service's own
``Session.apply``, as the server does), then ``Controller.solve``; ``OUT`` holds ``u`` and ``status``.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np

from wbc.qp.backends import proxsuite_build, use_portable_proxsuite


def main(spec_path: str, out_path: str) -> None:
    if not use_portable_proxsuite():
        raise SystemExit(f"proxsuite's portable build could not be loaded ({proxsuite_build()})")
    from wbc.service.operations import Session

    spec = json.loads(Path(spec_path).read_text())
    session = Session.from_stack(spec["stack"])
    operations = {int(k): v for k, v in spec["operations"].items()}
    with np.load(spec["states"]) as states:
        q, qd, t = states["q"], states["qd"], states["t"]
    u, status = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(t.size):
            if k in operations:
                op, fields = operations[k]
                session.apply(op, fields)
            result = session.ctrl.solve(q[k], qd[k], float(t[k]))
            u.append(result.u)
            status.append(result.status.value)
    np.savez(out_path, u=np.array(u), status=np.array(status), build=proxsuite_build())


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
