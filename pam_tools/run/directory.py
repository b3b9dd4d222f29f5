"""The run directory of one `pam-run`: its lock, run_params.yaml and context.json.

`claim_run_directory` makes <out> and locks it for one writer; `write_run_files` writes the
plan's run parameters (read by every node after the rig file) and the run context (kept in
the bag's metadata by the recorder). A file that cannot be written is one `RunError` line.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import stat
import subprocess
import time
from pathlib import Path
from typing import Any

import yaml

from pam_interfaces.config import ConfigError
from pam_tools.run.plan import RunPlan
from pam_tools.run.transport import describe as describe_transport

LOCK_NAME = ".pam-run.lock"


class RunError(Exception):
    """The run cannot go on (a full disk, a directory that cannot be written): one line, exit 1."""


class RosParamDumper(yaml.SafeDumper):
    """safe_dump, but `y`/`n` quoted: PyYAML writes them plain, rcl's parser reads them as booleans."""


def _represent_str(dumper: yaml.SafeDumper, value: str) -> yaml.Node:
    style = "'" if value in ("y", "Y", "n", "N") else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


RosParamDumper.add_representer(str, _represent_str)


def claim_run_directory(out: Path) -> int:
    """Create `out` and lock it for this run (one writer); returns the lock's file descriptor.

    The lock (`flock` on `<out>/.pam-run.lock`, held until pam-run exits, released by the kernel
    even on SIGKILL) is taken before the "already holds a bag" check, so of two pam-run started
    together on one directory exactly one runs and the other refuses without touching it.
    """
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", f"{out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        # O_NOFOLLOW: a `.pam-run.lock` symlink planted in a shared runs directory would have made
        # the ftruncate + write below destroy the file it points to
        fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise ConfigError("--out", f"{out / LOCK_NAME} is a symbolic link; not writing through it") from None
        raise ConfigError("--out", f"cannot write to {out}: {err.strerror}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise ConfigError("--out", f"{out / LOCK_NAME} is not a regular file")
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise ConfigError("--out", f"{out} is in use by another pam-run; choose another directory") from None
        raise ConfigError("--out", f"cannot lock {out}: {err.strerror}") from None
    if (out / "bag").exists():
        os.close(fd)
        raise ConfigError("--out", f"{out} already holds a bag; choose another directory")
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
    except OSError as err:
        os.close(fd)
        raise RunError(f"cannot write to {out}: {err.strerror}") from None
    return fd


def write_text(path: Path, text: str) -> None:
    """A run file, or one RunError line (a full disk, a directory gone read-only)."""
    try:
        path.write_text(text)
    except OSError as err:
        raise RunError(f"cannot write {path}: {err.strerror}") from None


def run_context(plan: RunPlan, package_version: str, git: str, wall_start_time: str) -> dict[str, str]:
    """context.json: what the run was, as strings (the recorder copies it into the bag's metadata)."""
    return {
        "rig_file": str(plan.rig_file),
        "rig_yaml": plan.rig_yaml,
        "controller": plan.controller,
        "scenario": plan.scenario,
        "duration_s": str(plan.duration_s),
        "mode": plan.mode,
        "standby": ",".join(plan.standby),
        "switch_schedule": ",".join(plan.switches),
        "seed": str(plan.seed),
        "package_version": package_version,
        "git_describe": git,
        "wall_start_time": wall_start_time,
        "ros_domain_id": plan.domain,
        "fastdds_transports": describe_transport(plan.env),
        "run_parameters_json": json.dumps(dict(plan.run_params)),
    }


def write_run_files(plan: RunPlan) -> None:
    """<out>/logs/, run_params.yaml and context.json of the locked run directory."""
    try:
        plan.logs_dir.mkdir(exist_ok=True)
    except OSError as err:
        raise RunError(f"cannot write to {plan.out}: {err.strerror}") from None
    context = run_context(plan, package_version(), git_describe(), time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    run_params: dict[str, Any] = dict(plan.run_params)
    write_text(plan.run_params_file, yaml.dump({"/**": {"ros__parameters": run_params}}, Dumper=RosParamDumper))
    write_text(plan.context_file, json.dumps(context, indent=2))


def git_describe() -> str:
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parent,
            timeout=5,
            check=False,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pam_rigs")
    except PackageNotFoundError:
        return "unknown"
