"""Issue 2: the wheel carries robots/, tasks/ and viz/, so a non-editable install works.

The wheel packs the compiled module that the editable install built from qpik/_core
(CMakeLists.txt, QPIK_PREBUILT_MODULE): the README's install command compiles it from
source in pip's isolated build; compiling the same sources a second time here took 2 min
and checked nothing more.
"""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_carries_data_and_works_when_installed(tmp_path):
    import qpik._compiled

    built = Path(qpik._compiled.__file__)
    # A build tree of its own: the install's may point into a deleted isolated environment.
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps",
                    "--no-build-isolation", "-q", "-w", str(tmp_path / "dist"),
                    f"--config-settings=build-dir={tmp_path / 'build'}",
                    f"--config-settings=cmake.define.QPIK_PREBUILT_MODULE={built}"],
                   check=True)
    (wheel,) = (tmp_path / "dist").glob("qpik-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for robot in ("planar2r", "planar3r", "polar", "srs7", "panda", "ur5", "baxter"):
        assert f"qpik/_data/robots/{robot}/robot.toml" in names
    assert "qpik/_data/robots/srs7/srs7.urdf" in names
    assert "qpik/_data/tasks/elbow_swing.toml" in names
    assert f"qpik/{built.name}" in names
    assert not any(n.startswith("qpik/_core/") for n in names)  # sources stay out
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    # The extension finds Pinocchio in the cmeel prefix beside it, as in site-packages.
    prefix = Path(subprocess.run([sys.executable, "-m", "cmeel", "cmake"], capture_output=True,
                                 text=True, check=True).stdout.strip())
    (site / "cmeel.prefix").symlink_to(prefix)
    # This environment's editable install would shadow the unpacked wheel: drop its finder.
    code = ("import sys; sys.meta_path[:] = [f for f in sys.meta_path "
            "if 'ScikitBuild' not in type(f).__name__]\n"
            "import qpik, qpik.paths as p, qpik._compiled as c\n"
            f"assert c.__file__.startswith({str(site)!r}), c.__file__\n"
            f"assert qpik.__file__.startswith({str(site)!r}), qpik.__file__\n"
            f"assert str(p.data_dir('robots')).startswith({str(site)!r})\n"
            "print(len(qpik.list_robots()), qpik.load_robot('srs7').nv)\n"
            # Issue 12 item 5: shipped task files by name, from a folder without them.
            "from qpik.cli import main\n"
            "main(['tasks']); main(['run', 'elbow_swing', '--steps', '3', '--json'])\n")
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    assert lines[0].split() == [str(len(list((ROOT / "robots").glob("*/robot.toml")))), "7"]
    listed = {line.split()[0]: line for line in lines[1:-1]}
    assert set(listed) == {p.stem for p in (ROOT / "tasks").glob("*.toml")}
    assert "swivel angle swung" in listed["elbow_swing"]
    import json

    report = json.loads(lines[-1])
    assert report["scenario"].startswith(str(site / "qpik" / "_data" / "tasks"))
    assert report["steps"] == 3
