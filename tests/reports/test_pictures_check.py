"""The picture check of the tests (tests/pictures.py) fails a blank figure."""

import matplotlib
import pytest

from tests.pictures import assert_drawn

matplotlib.use("Agg")


def test_a_frame_without_data_fails_and_a_coloured_line_passes(tmp_path):
    from matplotlib import pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    ax.set(title="State of charge: blank seed 1, 4 AGVs, 8 h", xlabel="h", ylabel="SoC (%)")
    ax.grid(True)
    fig.savefig(tmp_path / "blank.png")
    assert (tmp_path / "blank.png").stat().st_size > 5000  # what the old check accepted
    with pytest.raises(AssertionError, match="blank picture"):
        assert_drawn(tmp_path / "blank.png")
    ax.plot([0, 8], [80, 20], color="tab:blue")
    fig.savefig(tmp_path / "line.png")
    plt.close(fig)
    assert_drawn(tmp_path / "line.png")
