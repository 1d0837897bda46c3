"""Generate the ROS 2 interface packages PyPI lacks, with the ROS 2 code generators from PyPI.

``python -m evslip.ros2.build_msgs [--prefix DIR] [--force]`` (``make ros2`` runs it) builds
``event_camera_msgs`` (``EventPacket``), ``dvs_msgs`` (``Event``, ``EventArray``) and
``control_msgs`` (only the ``GripperCommand`` message and action) from their definitions in
``evslip/ros2/msgs/`` (the upstream ``.msg`` / ``.action`` files: same names, fields and so the
same RIHS01 type hashes, checked by the tests against a recording's) with ``ament_cmake`` and
``rosidl_default_generators`` (the ``[ros2]`` extra), Debian's ``cmake`` and ``g++``: the C, C++
and Python type supports of a normal ROS 2 build, installed as one ament prefix (default
``<venv>/ros2_msgs``). A stamp file holds a hash of the sources and tools: a second run with
nothing changed returns at once.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from evslip.errors import ConfigError, MissingDependencyError
from evslip.ros2 import env as ros2_env

SOURCES = Path(__file__).resolve().parent / "msgs"
STAMP = ".evslip-msgs-stamp"


def _fingerprint() -> str:
    h = hashlib.sha256()
    for path in sorted(SOURCES.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            h.update(str(path.relative_to(SOURCES)).encode())
            h.update(path.read_bytes())
    h.update(sys.version.encode())
    h.update(str(ros2_env.venv_prefix()).encode())
    try:
        from importlib.metadata import version

        h.update(version("ros-rosidl-generator-py").encode())
    except Exception:  # noqa: BLE001 - not installed: the build below says so
        pass
    return h.hexdigest()


def _check_tools() -> None:
    missing = [t for t in ("cmake", "g++", "make") if shutil.which(t) is None]
    if missing:
        raise MissingDependencyError("building the ROS 2 interface packages", "ros2",
                                     " ".join(missing))
    if ros2_env.missing() and ros2_env.missing().startswith("rclpy"):
        raise MissingDependencyError("building the ROS 2 interface packages", "ros2", "rclpy")
    share = ros2_env.venv_prefix() / "share"
    for need in ("ament_cmake", "rosidl_default_generators", "std_msgs", "action_msgs"):
        if not (share / need).is_dir():
            raise ConfigError(f"{need} is not installed in {ros2_env.venv_prefix()} "
                              "(pip install 'evslip[ros2]')")


def build(prefix: Path | None = None, *, force: bool = False, jobs: int = 2,
          quiet: bool = True) -> Path:
    """Build and install the packages into ``prefix``; returns it."""
    prefix = Path(prefix or ros2_env.msgs_prefix()).resolve()
    stamp = prefix / STAMP
    fp = _fingerprint()
    if not force and stamp.is_file() and stamp.read_text().strip() == fp and \
            ros2_env.missing() is None:
        return prefix
    _check_tools()
    venv = ros2_env.venv_prefix()
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(venv / "bin"), env.get("PATH", "")])
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix), str(venv)])
    env["CMAKE_PREFIX_PATH"] = env["AMENT_PREFIX_PATH"]
    env["PYTHONPATH"] = str(ros2_env.site_packages(prefix))
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] = "1"  # the generators' Python: no re-exec
    env["LD_LIBRARY_PATH"] = os.pathsep.join(ros2_env.library_dirs())
    build_root = prefix / "build"
    if stamp.exists():
        stamp.unlink()
    out = subprocess.DEVNULL if quiet else None
    for name in ros2_env.MSG_PACKAGES:
        start = time.monotonic()
        bdir = build_root / name
        if bdir.exists():
            shutil.rmtree(bdir)
        bdir.mkdir(parents=True)
        configure = ["cmake", "-S", str(SOURCES / name), "-B", str(bdir),
                     f"-DCMAKE_INSTALL_PREFIX={prefix}", f"-DPython3_EXECUTABLE={sys.executable}",
                     "-DBUILD_TESTING=OFF", "-DCMAKE_BUILD_TYPE=Release"]
        for cmd in (configure, ["cmake", "--build", str(bdir), "-j", str(jobs)],
                    ["cmake", "--install", str(bdir)]):
            log = bdir / "build.log"
            with open(log, "ab") as fh:
                proc = subprocess.run(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT)
            if proc.returncode:
                tail = log.read_text(errors="replace")[-3000:]
                raise ConfigError(f"building {name} failed ({' '.join(cmd[:2])} ...; log "
                                  f"{log}):\n{tail}")
        if not quiet or out is None:
            print(f"built {name} in {time.monotonic() - start:.1f} s", file=sys.stderr)
    shutil.rmtree(build_root, ignore_errors=True)
    stamp.write_text(fp + "\n")
    return prefix


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evslip.ros2.build_msgs",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--prefix", default=None, help="install prefix (default <venv>/ros2_msgs)")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    try:
        prefix = build(args.prefix, force=args.force, jobs=args.jobs, quiet=not args.verbose)
    except (ConfigError, MissingDependencyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(prefix)
    return 0


if __name__ == "__main__":
    sys.exit(main())
