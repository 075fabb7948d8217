"""The entry point of one node process: ``python -m vmrt.process`` (started by the launcher).

The launcher passes the node's launch record as JSON in ``VMRT_NODE``; this module finds
the plugin, validates its params, joins the Zenoh session, declares the node's liveliness
token, runs the plugin, and on SIGTERM/SIGINT asks the plugin's event loop to end.
"""

from __future__ import annotations

import ctypes
import faulthandler
import json
import logging
import os
import signal
import sys
import traceback
from dataclasses import asdict, dataclass, field

from vmrt.bus import ZenohSettings, open_session
from vmrt.errors import VmrtError

ENV = "VMRT_NODE"
#: the launcher sends it to a node that ignored SIGTERM for the grace period, just before
#: SIGKILL: the node's threads' Python stacks go to its log (why did it not stop?)
DUMP_STACKS = signal.SIGUSR1


@dataclass
class LaunchRecord:
    """Everything a node process needs (the launcher writes it, the process reads it)."""

    name: str
    plugin: str
    params: dict = field(default_factory=dict)
    remap: dict = field(default_factory=dict)
    namespace: str = "nao"
    sim_time: bool = False
    zenoh: dict = field(default_factory=dict)  # ZenohSettings.to_json()
    log_level: str = "INFO"

    def to_env(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_env(cls, text: str) -> LaunchRecord:
        return cls(**json.loads(text))


def die_with_parent(sig: int = signal.SIGKILL) -> None:
    """Linux: have the kernel send ``sig`` to this process when its parent dies, so that a
    launcher killed with SIGKILL leaves no orphan. No-op elsewhere."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)
    except OSError:
        pass


def main() -> int:
    raw = os.environ.get(ENV)
    if not raw:
        print("vmrt.process: this module is started by `vmrt up` (no VMRT_NODE in the environment)", file=sys.stderr)
        return 2
    rec = LaunchRecord.from_env(raw)
    # our loggers at the requested level; third-party libraries' chatter only from WARNING
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    logging.getLogger("vmrt").setLevel(rec.log_level)
    log = logging.getLogger(f"vmrt.node.{rec.name}")
    from vmrt.node import ZenohNode
    from vmrt.registry import discover

    try:
        spec = discover().get(rec.plugin, where=f"node {rec.name}")
        params = spec.params_model().model_validate(rec.params)
        session = open_session(ZenohSettings.from_json(rec.zenoh))
    except VmrtError as e:
        log.error("%s", e)
        return 2
    except Exception as e:  # pydantic.ValidationError: already checked by `vmrt check`
        log.error("node %s: %s", rec.name, str(e).replace("\n", "; "))
        return 2
    node = ZenohNode(spec, rec.name, session, namespace=rec.namespace, sim_time=rec.sim_time, remap=rec.remap)

    def on_signal(signum, frame):
        log.debug("signal %d: stopping", signum)
        node.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    faulthandler.register(DUMP_STACKS, all_threads=True)  # C-level: works while a thread blocks
    code = 0
    try:
        spec.run(node, params)
    except VmrtError as e:
        log.error("%s", e)
        code = 1
    except Exception:
        log.error("plugin %s crashed:\n%s", spec.name, traceback.format_exc().rstrip())
        code = 1
    finally:
        log.debug("plugin returned; closing the session")
        node.close()
        try:
            session.close()
        except Exception:
            pass
        log.debug("session closed")
    return code


if __name__ == "__main__":
    die_with_parent()
    launcher = os.environ.get("VMRT_LAUNCHER_PID")
    if launcher and os.getppid() != int(launcher):  # the launcher died before prctl took effect
        sys.exit(1)
    sys.exit(main())
