"""scripts/detector_agreement.py: the distance bins its recall is split by."""

import pytest
from scripts_loader import load_script

detector_agreement = load_script("detector_agreement")


def test_distance_bins_cover_from_the_docking_point_outwards():
    assert detector_agreement._distance_bins((0.5, 1.0, 2.0)) == ["0-0.5", "0.5-1", "1-2", "2+"]
    assert detector_agreement._distance_bins(()) == ["0+"]


@pytest.mark.parametrize("edges", [(1.0, 0.5), (0.0, 1.0), (1.0, 1.0)])
def test_edges_that_do_not_rise_are_refused_before_any_episode(edges):
    args = detector_agreement.Args(distance_edges=edges)
    with pytest.raises(SystemExit, match="--distance-edges must rise"):
        detector_agreement.main(args)
