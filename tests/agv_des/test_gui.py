"""--gui without a display: what can be checked is the command line, the settings file, the
colour hook and the option checks (the no-display error is in test_simulation)."""

import pathlib
import xml.etree.ElementTree as ET

import pytest

from agv_des import cli
from agv_des.sumo.gui import (STATE_COLOURS, GuiOptions, gui_command, gui_settings_xml,
                              options_of, write_gui_settings)
from reports.log import STATES
from tests.streams import FakeStream

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_paused_by_default_running_with_a_delay_never_quit_on_end():
    paused = gui_command("sumo-gui", ["-n", "x.net.xml"], GuiOptions(), "s.xml")
    assert paused == ["sumo-gui", "--gui-settings-file", "s.xml", "-n", "x.net.xml"]
    running = gui_command("sumo-gui", ["-n", "x.net.xml"], GuiOptions(delay_ms=50), "s.xml")
    assert running[:6] == ["sumo-gui", "--gui-settings-file", "s.xml", "--start", "--delay", "50"]
    for cmd in (paused, running):
        assert "--quit-on-end" not in cmd
    assert "--start" not in paused


def test_the_settings_file_draws_agvs_larger_in_their_own_colour(tmp_path):
    path = write_gui_settings(GuiOptions(delay_ms=20, exaggeration=5), folder=str(tmp_path))
    root = ET.parse(path).getroot()
    assert root.tag == "viewsettings" and root.find("delay").get("value") == "20"
    veh = root.find("scheme/vehicles")
    assert veh.get("vehicle_exaggeration") == "5" and veh.get("vehicleMode") == "0"
    assert float(veh.get("vehicle_minSize")) > 0
    assert ET.fromstring(gui_settings_xml(GuiOptions())).find("delay") is None


def test_every_state_has_a_colour_and_the_options_are_checked():
    assert set(STATE_COLOURS) == set(STATES)
    assert len(set(STATE_COLOURS.values())) == len(STATE_COLOURS)
    assert bool(GuiOptions()) and options_of(True) == GuiOptions()
    with pytest.raises(ValueError):
        GuiOptions(delay_ms=-1)


def test_set_state_colour_is_a_no_op_without_the_gui():
    from agv_des.sumo.bridge import SumoBridge

    bridge = SumoBridge.__new__(SumoBridge)  # no SUMO: only the hook's guard is exercised
    bridge._gui, bridge._vehicles = False, {}
    bridge.set_state_colour(1, "charging")  # nothing to call, nothing raised


def test_gui_delay_needs_gui(tmp_path, capsys):
    assert cli.main(["run", str(ROOT / "scenarios" / "paper_avoidance.toml"), "--gui-delay", "50",
                     "--out", str(tmp_path)]) == 2
    assert "--gui-delay: only with --gui" in capsys.readouterr().err



def test_run_progress_shows_simulated_time_and_tasks_on_a_terminal_only():
    from agv_des.commands.run import _Progress

    tty = FakeStream(True)
    with _Progress(3600.0, stream=tty) as bar:
        bar.update(1800.0, 12)
        bar.bar.refresh()
        assert "sim 0:30:00 / 1:00:00, 12 tasks done" in tty.text and " 50%" in tty.text
    quiet = FakeStream(False)
    with _Progress(3600.0, stream=quiet) as bar:
        bar.update(1800.0, 12)
    assert quiet.text == ""
