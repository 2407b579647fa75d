"""SequenceGaps: holes in a publisher's sequence numbers."""

from par4_runtime.sequence import SequenceGaps


def test_counts_holes_of_one_publisher():
    g = SequenceGaps()
    assert [g.update(s) for s in (1, 2, 3, 7, 8, 10)] == [0, 0, 0, 3, 0, 1]
    assert g.lost == 4


def test_no_count_without_numbers_for_a_restarted_writer_or_several_writers():
    g = SequenceGaps()
    assert g.update_info(None) == 0 and g.update_info({}) == 0 and g.last is None
    assert g.update_info({"publication_sequence_number": 5}) == 0
    assert g.update(1) == 0  # the writer restarted: its numbers start again
    assert g.update(3) == 1
    g.publishers = 2
    assert g.update(9) == 0  # two writers interleave: no hole can be told
    assert g.lost == 1
