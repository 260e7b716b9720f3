"""Watching a run in sumo-gui: the command line, the view settings, the colours by state.

Pure helpers of :meth:`agv_des.sumo.bridge.SumoBridge._start` (which alone talks to SUMO):

* without a delay sumo-gui opens **paused** (no ``--start``): press play to watch; with
  ``GuiOptions(delay_ms=...)`` it runs at once, waiting that many milliseconds per step;
* it **stays open** at the end (no ``--quit-on-end``): the run's report is written and the
  command ends while the window keeps the final state until you close it;
* AGVs are drawn ``exaggeration`` times their size (default 4: a 1 m AGV on a 1.6 m grid is
  a few pixels at the zoom that shows a whole hall) and at least ``min_size_px`` pixels, in
  the colour of their state (:data:`STATE_COLOURS`), set by
  :meth:`~agv_des.sumo.bridge.SumoBridge.set_state_colour`.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

__all__ = ["GuiOptions", "STATE_COLOURS", "gui_command", "gui_settings_xml",
           "write_gui_settings"]

#: RGBA per AGV state (the states of :data:`reports.log.STATES`); unknown states are grey
STATE_COLOURS: dict[str, tuple[int, int, int, int]] = {
    "idle": (160, 160, 160, 255),
    "parking": (120, 144, 156, 255),
    "to_pickup": (66, 165, 245, 255),
    "loading": (21, 101, 192, 255),
    "to_drop": (67, 160, 71, 255),
    "unloading": (27, 94, 32, 255),
    "to_charger": (255, 179, 0, 255),
    "waiting_charger": (255, 112, 67, 255),
    "waiting_queue": (240, 98, 146, 255),
    "stranded": (0, 0, 0, 255),
    "charging": (253, 216, 53, 255),
    "idle_charging": (255, 238, 150, 255),
    "waiting_traffic": (229, 57, 53, 255),
    "waiting_station": (171, 71, 188, 255),
    "broken": (33, 33, 33, 255),
}
UNKNOWN_COLOUR = (200, 200, 200, 255)


@dataclass(frozen=True)
class GuiOptions:
    """How sumo-gui shows a run. ``delay_ms=None`` opens it paused; a number runs it at once
    with that delay per simulation step (``--gui-delay MS``). Always true, so it can stand
    where a plain ``gui=True`` flag is expected."""

    delay_ms: float | None = None
    exaggeration: float = 4.0
    min_size_px: float = 6.0

    def __post_init__(self) -> None:
        if self.delay_ms is not None and not 0 <= self.delay_ms <= 60_000:
            raise ValueError(f"GuiOptions: expected a delay from 0 to 60000 ms, got {self.delay_ms}")
        if not 0 < self.exaggeration <= 100 or not 0 <= self.min_size_px <= 1000:
            raise ValueError("GuiOptions: expected 0 < exaggeration <= 100 and "
                             "0 <= min_size_px <= 1000")

    def __bool__(self) -> bool:
        return True


def options_of(gui: object) -> GuiOptions:
    """``gui`` as passed to the bridge (``True`` or :class:`GuiOptions`) -> options."""
    return gui if isinstance(gui, GuiOptions) else GuiOptions()


def gui_settings_xml(options: GuiOptions) -> str:
    """The ``--gui-settings-file`` text: a scheme drawing vehicles larger, in their own colour
    (``vehicleMode="0"``: the colour given per vehicle), with the delay when one is set."""
    delay = "" if options.delay_ms is None else \
        f"    <delay value={quoteattr(f'{options.delay_ms:g}')}/>\n"
    return ("<viewsettings>\n" + delay +
            "    <scheme name=\"agv-des\">\n"
            "        <vehicles vehicleMode=\"0\" vehicleQuality=\"2\" "
            f"vehicle_minSize={quoteattr(f'{options.min_size_px:g}')} "
            f"vehicle_exaggeration={quoteattr(f'{options.exaggeration:g}')} "
            "vehicle_constantSize=\"0\" showBlinker=\"0\"/>\n"
            "    </scheme>\n"
            "</viewsettings>\n")


def write_gui_settings(options: GuiOptions, folder: str | None = None) -> str:
    """Write :func:`gui_settings_xml` to a new file (in ``folder``, else the temp folder);
    returns its path. sumo-gui reads it once at start, so the caller may remove it then."""
    fd, path = tempfile.mkstemp(prefix="agv-des-gui-", suffix=".xml", dir=folder)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(gui_settings_xml(options))
    return path


def gui_command(binary: str, args: list[str], options: GuiOptions, settings_file: str) -> list[str]:
    """sumo-gui's command line (traci adds ``--remote-port``): paused unless a delay is set,
    never ``--quit-on-end``."""
    cmd = [binary, "--gui-settings-file", settings_file]
    if options.delay_ms is not None:
        cmd += ["--start", "--delay", f"{options.delay_ms:g}"]
    return cmd + list(args)
