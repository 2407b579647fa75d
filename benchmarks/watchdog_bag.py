"""The servo's watchdog read from a run's bag, in the nodes' own times (no listening process).

    .venv/bin/python benchmarks/watchdog_bag.py BAG [--after UNIX_S]

A run whose vision stops (``benchmarks/faults.py`` kills it) ends its edges; the servo's watchdog
timer must then publish a zero command. From the bag, with the stamps the nodes wrote:

- ``last_good``: the last ``servo/status`` of the control law (SERVOING or one of its outcomes)
  before it, its header stamp being the stamp of the edges (of the image) it answered;
- ``first_zero``: the first status sent after the fault out of the control law (HOLDING: zero
  joint velocities; the watchdog's has the servo's clock at its publish as stamp), and the first
  zero ``servo/commands`` after the last non-zero one (its DDS source time: when the servo sent it);
- ``robot_stopped``: the first ``joint_states`` of the sim with zero velocity after the last good
  frame (stamped with its due time) after which the robot does not move again (``robot_first_zero``:
  the first one, the robot may move again after it when the sim held it between late commands);
- ``last_edges``: the newest ``leg_edges`` stamp and when the vision sent it.

Every time is relative to the last good frame's stamp, the servo's guarantee being stated against
it: ``watchdog_ms`` = when the servo sent its first zero (the status's DDS source time) - last good
stamp. ``first_zero_stamp_ms`` is that status's stamp: the servo's clock for the watchdog timer's
zero, but the stamp of the edges it refused for a zero answering (too old) edges. ``status_hole`` says whether the
recorder missed statuses between the two (publisher sequence numbers), then ``last_good`` may be
older than the servo's real last one (the watchdog is then overstated, never understated).
``stale_commands``: non-zero statuses published more than the watchdog time after their frame's
stamp (DDS source time - stamp), over the whole bag; the status is sent right after its command,
so this counts a command late by at most the time between the two publishes.

The stamped commands (``servo/commands_stamped``, the ones the sim executes) and what the robot did
with them, over the whole bag, the sim's ``max_command_age`` being ``--max-age``:

- ``late_stamped_sent``: non-zero stamped commands sent (DDS source time) more than ``max_age``
  after their stamp: the sim receives them later still, so it must refuse every one;
- ``stale_motion``: joint states of the sim at time t (their stamp) with a non-zero velocity while
  the newest non-zero stamped command sent before t is older than ``max_age`` plus the time the
  sim takes to stop from the run's top speed at its acceleration limit (``--accel``) plus two
  joint-state periods: the robot moving on a command it should have refused or dropped (target 0;
  a command already sent but not yet received only makes the check more lenient, never stricter);
  judged only where the bag holds every command sent around t (``stale_motion_judged``: the
  recorder, below the loop, misses some); ``stale_motion_ms`` the worst such t - (stamp + max_age);
- ``robot_stopped_ms`` (above) against ``max_age``: the sim drops a command at its stamp + max_age.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from par4_bag.decode import deserialize, header_stamp_ns
from par4_bag.reader import open_bag

LAW_STATES = (1, 2, 5, 6)  # ServoStatus SERVOING, CONVERGED, SETTLED, STALLED: the control law answers
TOPICS = ("/servo/status", "/servo/commands", "/servo/commands_stamped", "/leg_edges", "/joint_states")


def _ms(ns: int | None) -> float | None:
    return None if ns is None else round(ns * 1e-6, 2)


def stale_motion(stamped: list[tuple[int, int, bool, int]], joints: list[tuple[int, float]], max_age_s: float,
                 accel: float) -> dict[str, Any]:
    """The robot moving on stale commands (module docstring): ``stamped`` (source time, stamp,
    non-zero, publisher sequence number) of the stamped commands, ``joints`` (stamp, largest |qdot|)
    of the sim's joint states. A joint state is judged only when the bag holds every command the
    servo sent from the last non-zero one before it to the first one after it (no hole in their
    sequence numbers: the recorder, below the loop, misses some): ``stale_motion_judged``."""
    if not stamped or not joints:
        return {"stale_motion": None}
    top = max(v for _, v in joints)
    period = float(np.median(np.diff(sorted(t for t, _ in joints)))) if len(joints) > 1 else 0.0
    allowance = int((max_age_s + top / accel) * 1e9 + 2 * period)
    cmds = sorted(stamped, key=lambda c: c[3])
    sent = np.array([c[0] for c in cmds], dtype=np.int64)
    seq = np.array([c[3] for c in cmds], dtype=np.int64)
    last_moving = np.full(len(cmds), -1)
    newest = np.zeros(len(cmds), dtype=np.int64)  # the newest non-zero stamp up to each command
    for k, (_, st, moving, _) in enumerate(cmds):
        last_moving[k] = k if moving else (last_moving[k - 1] if k else -1)
        newest[k] = max(st if moving else 0, newest[k - 1] if k else 0)
    bad = judged = worst = 0
    for t, v in joints:
        if v == 0.0:
            continue
        j = int(np.searchsorted(sent, t, side="right")) - 1  # the last command sent before t
        if j < 0 or j + 1 >= len(cmds) or last_moving[j] < 0:
            continue
        i = int(last_moving[j])
        if seq[j + 1] - seq[i] != j + 1 - i:  # a command the bag lacks was sent in between
            continue
        judged += 1
        if t - int(newest[i]) > allowance:
            bad += 1
            worst = max(worst, t - int(newest[i]) - int(max_age_s * 1e9))
    return {"stale_motion": bad, "stale_motion_judged": judged, "stale_motion_ms": _ms(worst) if bad else 0.0,
            "stale_motion_allowance_ms": _ms(allowance)}


def watchdog_from_bag(bag: Path | str, after_ns: int = 0, watchdog_s: float = 0.05, max_age_s: float = 0.05,
                      accel: float = 50.0) -> dict[str, Any]:
    """The watchdog's times in ``bag`` for the first hold sent after ``after_ns`` (wall clock [ns],
    the fault's time; 0: anywhere), and the stamped commands' checks (the sim's ``max_age_s``,
    ``acceleration_limit`` ``accel``); see the module docstring. Missing pieces: ``error`` says which."""
    b = open_bag(bag)
    status, commands, edges, joints = [], [], [], []
    stamped: list[tuple[int, int, bool, int]] = []
    for m in b.messages():
        if m.topic == "/servo/status":
            s = deserialize("par4_interfaces/msg/ServoStatus", m.data, m.definition)
            status.append((m.publish_time, m.sequence, header_stamp_ns(m.data), int(s.state),
                           bool(np.any(np.asarray(s.joint_velocities))), list(s.reasons), str(s.reason)))
        elif m.topic == "/servo/commands":
            c = deserialize("std_msgs/msg/Float64MultiArray", m.data, m.definition)
            commands.append((m.publish_time, bool(np.any(np.asarray(c.data)))))
        elif m.topic == "/servo/commands_stamped":
            c = deserialize("sensor_msgs/msg/JointState", m.data, m.definition)
            stamped.append((m.publish_time, header_stamp_ns(m.data), bool(np.any(np.asarray(c.velocity))),
                            m.sequence))
        elif m.topic == "/leg_edges":
            edges.append((header_stamp_ns(m.data), m.publish_time))
        elif m.topic == "/joint_states":
            joints.append(m)
    out: dict[str, Any] = {"statuses": len(status), "commands": len(commands), "edges": len(edges),
                           "joint_states": len(joints), "bag_complete": b.complete}
    status.sort()
    stale = [(pub - st) for pub, _, st, _, moving, *_ in status if moving and st is not None
             and pub - st > watchdog_s * 1e9]
    out["stale_commands"] = len(stale)
    out["worst_stale_ms"] = _ms(max(stale)) if stale else 0.0
    late = [sent - st for sent, st, moving, _ in stamped if moving and st is not None and sent - st > max_age_s * 1e9]
    out["stamped_commands"] = len(stamped)
    out["late_stamped_sent"] = len(late)
    out["late_stamped_sent_ms"] = sorted(_ms(x) for x in late)
    speeds = []
    for m in joints:
        st = header_stamp_ns(m.data)
        js = deserialize("sensor_msgs/msg/JointState", m.data, m.definition)
        if st is not None and len(js.velocity):
            speeds.append((st, float(np.max(np.abs(np.asarray(js.velocity))))))
    speeds.sort()
    out.update(stale_motion([c for c in stamped if c[1] is not None], speeds, max_age_s, accel))
    # the first hold (zero velocity, not the law) sent after the fault, and the law's last before it
    k = next((k for k, s in enumerate(status) if s[0] >= after_ns and s[3] not in LAW_STATES), None)
    if k is None:
        out["error"] = "no zero command (a status out of the control law) after the fault time"
        return out
    zero = status[k]
    last_good = next((s for s in reversed(status[:k]) if s[3] in LAW_STATES), None)
    if last_good is None or last_good[2] is None:
        out["error"] = "no status of the control law before the first zero command"
        return out
    t0 = last_good[2]
    out["last_good_stamp_ns"] = t0
    out["last_good_published_ms"] = _ms(last_good[0] - t0)  # its own latency: frame -> command sent
    out["first_zero_reasons"] = zero[5]
    out["first_zero_reason"] = zero[6]  # the watchdog's says which rule fired (age by stamp, since received)
    out["watchdog_ms"] = _ms(zero[0] - t0)
    out["first_zero_stamp_ms"] = _ms(zero[2] - t0)
    out["status_hole"] = zero[1] - last_good[1] != 1
    nonzero_cmd = [t for t, moving in commands if moving and t <= zero[0]]
    last_cmd = max(nonzero_cmd, default=None)
    first_zero_cmd = next((t for t, moving in commands if not moving and last_cmd is not None and t > last_cmd), None)
    out["first_zero_command_ms"] = _ms(None if first_zero_cmd is None else first_zero_cmd - t0)
    newer = [e for e in edges if e[0] is not None and e[0] >= t0]
    if newer:
        last_edges = max(newer)
        out["last_edges_stamp_ms"] = _ms(last_edges[0] - t0)  # > 0: the servo never answered these
        out["last_edges_sent_ms"] = _ms(last_edges[1] - t0)
        out["watchdog_from_last_edges_sent_ms"] = _ms(zero[0] - last_edges[1])
    # the robot at rest after t0, and for good (at 250 Hz the sim also holds between late commands)
    first_zero = next((st for st, v in speeds if st > t0 and v == 0.0), None)
    moving_after = [st for st, v in speeds if st > t0 and v != 0.0]
    stopped = next((st for st, v in speeds if st > t0 and v == 0.0 and (not moving_after or st > moving_after[-1])),
                   None)
    out["robot_first_zero_ms"] = _ms(None if first_zero is None else first_zero - t0)
    out["robot_stopped_ms"] = _ms(None if stopped is None else stopped - t0)
    # what the servo and the vision sent around the stop, relative to t0 [ms]: statuses (sent, stamp,
    # state, reason) and edges (sent, stamp), from 30 ms before t0 to the first zero
    window = (t0 - 30_000_000, zero[0])
    out["timeline"] = {
        "status": [(_ms(x[0] - t0), _ms(x[2] - t0), x[3], x[6][:90]) for x in status
                   if window[0] <= x[0] <= window[1] and x[2] is not None],
        "edges": [(_ms(sent - t0), _ms(st - t0)) for st, sent in sorted(edges, key=lambda e: e[1])
                  if st is not None and window[0] <= sent <= window[1]]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag")
    ap.add_argument("--after", type=float, default=0.0, help="the fault's time [s since the epoch]")
    ap.add_argument("--watchdog", type=float, default=0.05, help="the servo's watchdog_timeout [s]")
    ap.add_argument("--max-age", type=float, default=0.05, help="the sim's max_command_age [s]")
    ap.add_argument("--accel", type=float, default=50.0, help="the sim's acceleration_limit [rad/s^2]")
    args = ap.parse_args()
    print(json.dumps(watchdog_from_bag(Path(args.bag), int(args.after * 1e9), args.watchdog, args.max_age,
                                       args.accel), indent=1))


if __name__ == "__main__":
    main()
