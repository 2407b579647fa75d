"""``par4 view BAG``: a recorded run served to Foxglove as the live view serves a running one."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from par4_bag.decode import DecodeError, deserialize, transcode
from par4_bag.reader import open_bag
from par4_bringup.foxglove_view import LoopView
from par4_description import names


def handlers(view: LoopView) -> dict[str, Callable[[str, bytes], None]]:
    """Bag topic -> what to do with a message of it (type name, CDR bytes): read in place as the
    view node reads its topics, decoded only when a message is not of the shape it reads."""
    def decoder(type_name: str) -> Callable[[bytes], object]:
        return lambda data: deserialize(type_name, data)

    return {
        "/" + names.IMAGE: lambda _t, data: view.image_cdr(data),
        "/" + names.LEG_EDGES: lambda t, data: view.edges_any(data, decoder(t)),
        "/" + names.SERVO_DESIRED_EDGES: lambda t, data: view.edges_any(data, decoder(t), desired=True),
        "/" + names.SERVO_STATUS: lambda t, data: view.status_any(data, decoder(t)),
        "/" + names.ROBOT_MARKERS: lambda _t, data: view.markers_cdr(data),
        names.TF: lambda _t, data: view.tf_cdr(data),
        names.TF_STATIC: lambda _t, data: view.tf_cdr(data, static=True),
    }


def play(bag_path: str | Path, view: LoopView, speed: float = 1.0, stop: Callable[[], bool] = lambda: False) -> int:
    """Send the bag's messages to ``view`` at ``speed`` times their recorded pace (0: as fast as
    possible); return how many were sent. Undecodable messages are skipped. A topic recorded with an
    older layout of its type is re-encoded in the installed one first (:func:`par4_bag.decode.transcode`)."""
    bag = open_bag(bag_path)
    table = handlers(view)
    wall0 = time.monotonic()
    t0 = bag.start_ns or 0
    sent = 0
    for m in bag.messages(topics=[t for t in table if t in bag.topics]):
        if stop():
            break
        if speed > 0:
            delay = (m.log_time - t0) * 1e-9 / speed - (time.monotonic() - wall0)
            if delay > 0:
                time.sleep(delay)
        try:
            table[m.topic](m.type_name, transcode(m))
        except DecodeError:
            continue
        sent += 1
    return sent
