"""What ``ros2 launch auv_bringup mission.launch.py`` does with the mission's four nodes, without ``launch``
(not installable here: TOOLCHAIN.md), for the tests that signal a launched mission.

``python tests/launch_like.py OUT_DIR [--scenario NAME] [--duration S]`` starts the table of
``auv_bringup.graph`` (``NODES`` then ``RECORDER``) as ``python -m <module> --ros-args --params-file
mission.yaml --params-file <the scenario's values>`` children in its own process group, as launch_ros's
``Node`` actions do (each node's parameters: ``graph.scenario_parameters``, exactly what the launch file
passes; the recorder writes ``OUT_DIR/bag``), with the process supervision of launch 3.x:

* SIGINT or SIGTERM to this process: shutdown, i.e. SIGINT to every child still running (launch's
  ``ExecuteProcess`` on shutdown), SIGTERM to those left after 5 s, SIGKILL after 10 s; a second signal
  while shutting down is ignored (launch: "user interrupted with ctrl-c (SIGINT) again, ignoring...");
* the ``OnProcessExit`` handler of the launch file: when ``sim_node`` exits, the same shutdown;
* exit 0 when every child exited 0, else 1.  ``OUT_DIR/exits.json`` gets each child's exit status
  (negative: killed by that signal), ``OUT_DIR/logs/<node>.log`` its output.

A terminal's Ctrl-C reaches the whole process group (this process and every node) and launch then sends
its own SIGINT: ``os.killpg`` of this process's group does the same here.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

SIGTERM_AFTER_S = 5.0     # launch's sigterm_timeout
SIGKILL_AFTER_S = 10.0    # launch's sigkill_timeout (counted from the SIGTERM)


def _params_file(path: Path, name: str, values: dict) -> Path:
    from auv_msgs_py.params import nest_parameters
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({name: {'ros__parameters': nest_parameters(values)}}, sort_keys=False))
    return path


def node_commands(out: Path, scenario: str, duration: float | None) -> dict[str, list[str]]:
    """The command line of each node of the launch file, in its start order."""
    from auv_bringup import graph
    from auv_bringup.scenarios import load_scenario

    sc = load_scenario(scenario)
    if duration is not None:
        sc = sc.with_changes(duration=float(duration))
    values = graph.scenario_parameters(sc, out)
    values['sim_node']['real_time_factor'] = 0.0
    mission = str(graph.params_file())
    cmds = {}
    for node in graph.NODES:
        extra = _params_file(out / 'params' / f'{node.name}.yaml', node.name, values[node.name])
        cmds[node.name] = [sys.executable, '-m', node.module, '--ros-args', '--params-file', mission,
                           '--params-file', str(extra)]
    rec = _params_file(out / 'params' / 'recorder_node.yaml', 'recorder_node', {'output': str(out / 'bag')})
    cmds['recorder_node'] = [sys.executable, '-m', graph.RECORDER.module, '--ros-args', '--params-file', mission,
                             '--params-file', str(rec)]
    return cmds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('out')
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--duration', type=float, default=None)
    args = ap.parse_args(argv)
    out = Path(args.out)
    (out / 'logs').mkdir(parents=True, exist_ok=True)
    shutdown = []

    def on_signal(signum, frame):
        if not shutdown:
            shutdown.append((time.monotonic(), signal.Signals(signum).name))
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    procs: dict[str, subprocess.Popen] = {}
    for name, cmd in node_commands(out, args.scenario, args.duration).items():
        with open(out / 'logs' / f'{name}.log', 'w') as log:
            procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    (out / 'pids.json').write_text(json.dumps({n: p.pid for n, p in procs.items()}))
    sent: dict[str, str] = {}
    while any(p.poll() is None for p in procs.values()):
        time.sleep(0.02)
        if not shutdown and procs['sim_node'].poll() is not None:
            shutdown.append((time.monotonic(), 'sim_node exited'))          # the launch file's OnProcessExit
        if not shutdown:
            continue
        waited = time.monotonic() - shutdown[0][0]
        for name, p in procs.items():
            if p.poll() is not None:
                continue
            step = ('SIGKILL' if waited > SIGTERM_AFTER_S + SIGKILL_AFTER_S else
                    'SIGTERM' if waited > SIGTERM_AFTER_S else 'SIGINT')
            if sent.get(name) != step:
                sent[name] = step
                p.send_signal(getattr(signal, step))
    exits = {n: p.returncode for n, p in procs.items()}
    (out / 'exits.json').write_text(json.dumps({'exits': exits, 'shutdown': shutdown[0][1] if shutdown else None,
                                                'escalated': {n: s for n, s in sent.items() if s != 'SIGINT'}}))
    return 0 if all(c == 0 for c in exits.values()) else 1


if __name__ == '__main__':
    raise SystemExit(main())
