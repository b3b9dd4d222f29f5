"""pam-identify's standard errors against the scatter of fits over independent sensor noise.

The single PAM's 3 s steps run, recorded in-process once per noise seed (the rig file's sensor
noise and quantisation), fitted for S at 2 bar and the regulator time constant from the rig
file's values. Prints the sample standard deviation of the fitted values over the seeds, the
mean reported standard error and their ratio (1 when the errors are right; with N seeds the
ratio itself scatters by about 1 / sqrt(2 (N - 1))).

    .venv/bin/python bench/calibrate_standard_errors.py --seeds 24
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from pathlib import Path

import numpy as np

from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.inprocess import run_inprocess
from pam_sim.models import build_model
from pam_tools.calibrate.fit import Problem, fit
from pam_tools.calibrate.parameters import resolve
from pam_tools.calibrate.recording import load_recording, write_inprocess_bag

CONFIG = Path(__file__).resolve().parents[1] / "config"
NAMES = ("plant.params.spring_n_per_m[2]", "plant.params.regulator_time_constant_s")


def main() -> None:
    options = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    options.add_argument("--seeds", type=int, default=24)
    options.add_argument("--duration", type=float, default=3.0, help="s of the steps run")
    args = options.parse_args()
    nominal = read_rig_file(CONFIG / "single_pam.yaml")
    rig = rig_section(nominal)
    schema = type(build_model(nominal["plant"]).params)
    fit_params = resolve(list(NAMES), schema, nominal["plant"]["params"])
    values, errors = [], []
    for seed in range(args.seeds):
        true = copy.deepcopy(nominal)
        true["plant"]["seed"] = 1000 + seed
        result = run_inprocess(true, "pid", "steps", args.duration)
        with tempfile.TemporaryDirectory() as directory:
            bag = write_inprocess_bag(Path(directory) / "bag", true, result, "pid", "steps")
            recording = load_recording(bag, rig.namespace, rig.outputs, rig.chambers, ("applied", "measured"))
            fitted = fit(Problem(rig, nominal["plant"], fit_params, [recording]), check=False)
        values.append(fitted.values)
        errors.append(fitted.standard_errors)
    scatter, reported = np.std(values, axis=0, ddof=1), np.mean(errors, axis=0)
    print(f"{args.seeds} seeds, {args.duration} s steps run")
    print("| parameter | scatter over seeds | mean reported SE | ratio |")
    print("|---|---|---|---|")
    for name, s, e in zip(NAMES, scatter, reported, strict=True):
        print(f"| {name} | {s:.4g} | {e:.4g} | {s / e:.2f} |")


if __name__ == "__main__":
    main()
