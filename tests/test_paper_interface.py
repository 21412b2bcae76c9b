"""tddob.paper.interface: the torque-rate limit study of the paper's STD DOB (short runs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tddob.paper import interface


def test_study_numbers_figure_and_report_section(tmp_path: Path) -> None:
    report = tmp_path / "REPORT.md"
    report.write_text("# REPORT\n")
    files = interface.write(tmp_path, 1e-3, substeps=1, duration=1.2, report=report)
    assert Path(files["fig_interface.png"]).stat().st_size > 0
    import json

    doc = json.loads(Path(files["interface.json"]).read_text())
    c = doc["cases"]
    ideal, r3, no_aw = c["ideal"], c["rate_1e3"], c["rate_1e3_no_aw"]
    # the first command is the same law's (the limit only clips what is applied)
    assert ideal["first_command_Nm"] == r3["first_command_Nm"]
    np.testing.assert_allclose(r3["first_rate_over_limit"],
                               np.abs(ideal["first_command_Nm"]) / 1e-3 / 1e3)
    assert ideal["rate_limited_fraction"] == 0.0 < r3["rate_limited_fraction"] <= 1.0
    # applied torque: at most 1 N m per period from 0, so <= 1201 N m over 1.2 s
    assert max(r3["peak_tau_applied_Nm"]) <= 1201.0 + 1e-9
    # without anti-windup the command runs away from what is applied
    assert max(no_aw["peak_tau_cmd_Nm"]) > 10 * max(r3["peak_tau_cmd_Nm"])
    a = doc["analysis"]
    assert a["applied"]["nominal"] == a["no_anti_windup"]["nominal"]
    assert a["no_anti_windup"]["missed_every"]["2"] > a["applied"]["missed_every"]["2"]
    text = report.read_text()
    assert text.startswith("# REPORT\n\n## The real interface")
    assert f"{100 * r3['rate_limited_fraction']:.0f} %" in text
