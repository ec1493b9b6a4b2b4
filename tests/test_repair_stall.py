"""When the cut repair gives up (`repair._stalled`): only after STALL_ROUNDS rounds, only far from the limits
and barely moving. The slow test_cut test with 40 mm edges runs it on a real surface."""

from __future__ import annotations

from nestcraft.tasks.cut.repair import STALL_FAR, STALL_ROUNDS, _stalled

# (bad faces, worst share) at the start of rounds 0-4 of the 40 mm outer's repair (test_cut, measured); it ended
# after round 6 with 101 bad faces and a 25.7 mm shortest edge (share 0.641)
OUT_OF_REACH = [(166, 0.181), (116, 0.578), (106, 0.584), (107, 0.615), (100, 0.627)]


def test_never_within_the_first_rounds():
    stuck = [(50, 0.3)] * (STALL_ROUNDS + 1)
    assert not any(_stalled(stuck[:k]) for k in range(1, STALL_ROUNDS + 1))
    assert _stalled(stuck)


def test_the_out_of_reach_edge_limit_stalls():
    assert not any(_stalled(OUT_OF_REACH[:k]) for k in range(1, len(OUT_OF_REACH) + 1))  # many faces fixed
    assert _stalled([*OUT_OF_REACH, (101, 0.634), (101, 0.641)])  # then a few hundredths a round


def test_fixing_faces_gaining_or_nearing_the_limits_goes_on():
    base = [(40, 0.50)] * STALL_ROUNDS
    assert not _stalled([*base, (35, 0.50)])  # fixed over 10 % of the bad faces
    assert not _stalled([*base, (40, 0.56)])  # the worst face gained 0.06 of the limits
    assert not _stalled([(3, STALL_FAR)] * (STALL_ROUNDS + 1))  # close to the limits: a few more rounds may do
    assert _stalled([*base, (37, 0.54)])
