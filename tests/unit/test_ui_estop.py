"""The panel's words for the safety stop (web_ui/panel.py), without a browser."""

from __future__ import annotations

from protocol.vocabulary import StopCause
from web_ui.panel import STOP_CAUSE_TEXT, estop_markdown


def test_the_panel_says_what_stopped_the_robot_in_the_order_it_happened():
    assert estop_markdown(False, ()).startswith("following")
    text = estop_markdown(True, (StopCause.OPERATOR, StopCause.FORCE))
    assert text == "**STOPPED**: e-stop pressed, force over its limit"
    assert set(STOP_CAUSE_TEXT) == set(StopCause)  # every cause has its words
