"""ProcessGroup.stop leaves no process running, whatever order it is given."""

import sys

from par4_runtime.processes import NodeProcess, ProcessGroup

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]


def test_stop_in_an_order_also_stops_the_nodes_it_does_not_name(tmp_path):
    group = ProcessGroup()
    named = group.add(NodeProcess("named", SLEEPER, log_dir=tmp_path))
    other = group.add(NodeProcess("other", SLEEPER, log_dir=tmp_path))
    assert named.alive() and other.alive()
    codes = group.stop(timeout=5.0, order=[named])
    assert list(codes) == ["named", "other"]
    assert not named.alive() and not other.alive()
