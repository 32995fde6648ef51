"""Issue 2: Example 3-2 part 3 reproduces Figures 3-7/3-8 (spikes near A, D and B-C)."""

import json
import subprocess
import sys


def test_example_3_2_command_writes_plot_and_shows_spikes(tmp_path):
    png = tmp_path / "fig.png"
    out = subprocess.run([sys.executable, "-m", "qpik.cli", "example", "3-2", "--plot",
                          str(png)], capture_output=True, text=True, check=True).stdout
    assert png.stat().st_size > 20_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    peaks = json.loads(out.split("peaks-json ", 1)[1])
    calm = max(peaks["exact_theta1_mid"], peaks["exact_theta2_mid"])
    # Both velocities spike near A and D (radial motion of an almost extended arm) ...
    for seg in ("A", "D"):
        assert peaks[f"exact_theta1_{seg}"] > 2 * calm
        assert peaks[f"exact_theta2_{seg}"] > 3 * calm
    # ... and θ̇1 grows large between B and C, near the origin.
    assert peaks["exact_theta1_BC"] > 4 * calm
    # The damped inverse bounds the speeds at the cost of a (bounded) tracking error.
    assert peaks["damped_theta2_max"] < peaks["exact_theta2_A"]
    assert 1e-4 < peaks["damped_error_max_m"] < 0.1
