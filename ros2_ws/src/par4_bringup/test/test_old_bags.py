"""A bag recorded before ``LegEdge.status`` and ``ServoStatus.reasons`` (``synthetic.write_bag(...,
old_layout=True)``: the older schema text and CDR) reads in every tool as the same run recorded now:
reprocess, ``par4 view BAG``'s player, a goal taken from a bag."""

import numpy as np
import pytest

from par4_bag import synthetic
from par4_bag.reader import open_bag
from par4_bringup.reprocess import ServoResult, reprocess_servo
from par4_bringup.view_bag import play
from par4_interfaces.msg import LegEdges, ServoStatus
from par4_servo.goal_io import load_goal_edges

FRAMES = 20


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return (synthetic.write_bag(root / "new", frames=FRAMES),
            synthetic.write_bag(root / "old", frames=FRAMES, old_layout=True))


class FromEdges:
    """A servo stage whose answer is made of the decoded edges and joints (so a misread shows)."""

    def process(self, edges, joints, stamp_ns):
        return ServoResult(edges.normal_pixel[:4, 2] * 1e-3 + joints, float(edges.valid.sum()), 1)


def test_reprocess_gives_the_same_comparison(bags):
    new, old = bags
    a, b = (reprocess_servo(open_bag(p), FromEdges()) for p in (new, old))
    assert b.frames == FRAMES and b.matched == FRAMES  # every recorded status paired with its edges
    assert b.overall["state agrees [%]"] == 100.0  # the recorded states, read from the old layout
    assert (a.rows, a.overall, a.notes) == (b.rows, b.overall, b.notes)


class View:
    """Stands in for LoopView: keeps what view_bag's player hands it, each message decoded as the
    player says (so a message handed in an older layout shows)."""

    def __init__(self):
        self.got = {"edges": [], "desired": [], "status": []}

    def image_cdr(self, data):
        pass

    def edges(self, msg, desired=False):
        self.got["desired" if desired else "edges"].append(msg)

    def status(self, msg):
        self.got["status"].append(msg)

    def edges_any(self, data, decode, desired=False):
        self.edges(decode(data), desired)

    def status_any(self, data, decode):
        self.status(decode(data))

    def markers(self, msg):
        pass

    def tf(self, msg):
        pass


def test_the_view_player_sends_installed_messages(bags):
    new, old = bags
    va, vb = View(), View()
    na, nb = play(new, va, speed=0), play(old, vb, speed=0)
    assert na == nb == 3 * FRAMES + 1  # image, edges and status of each frame, and s*
    assert all(isinstance(m, LegEdges) for m in vb.got["edges"] + vb.got["desired"]) and len(vb.got["edges"]) == FRAMES
    assert all(isinstance(m, ServoStatus) and list(m.reasons) == [] for m in vb.got["status"])
    assert vb.got == va.got


def test_a_goal_from_an_old_bag(bags):
    new, old = bags
    a, qa, _ = load_goal_edges(new, topic="/leg_edges")
    b, qb, _ = load_goal_edges(old, topic="/leg_edges")
    assert b == a and all(e.status == 0 for e in b.edges)
    assert qb is not None and np.array_equal(qa, qb)
