"""``mkrobot estimator``: the state estimator designed for a sensor description, and what it
promises (docs/estimation.md)."""
from __future__ import annotations

from mkrobot.cli.common import UsageError, add_model_options, model_of, progress

#: Units of the corrected states, in ``estimation.filter.CORRECTED`` order.
UNITS = ("rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")


def add_parser(sub) -> None:
    p = sub.add_parser("estimator", help="design the state estimator for a sensor description")
    p.add_argument("--sensors", metavar="F.toml", required=True,
                   help="the sensor description (examples/sensors/typical.toml)")
    p.add_argument("--sample-time", type=float, metavar="TS",
                   help="the controller's sample time [s] (default: the file's)")
    add_model_options(p)
    p.add_argument("--json", metavar="F", help="write the design as JSON (- for standard output)")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.cli.generate import estimator_design
    from mkrobot.estimation.filter import CORRECTED, READINGS
    from mkrobot.files import json_text, output_file

    target = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    model = model_of(args)
    design = estimator_design(args, model)
    if design is None:
        raise UsageError("--sensors: needed")
    progress(f"estimator for {args.sensors} at {design.sample_time:g} s: a constant-gain "
             "extended Kalman filter (docs/estimation.md)")
    print(f"{'state':<6} {'sigma':>10} {'offset':>10} {'rounding':>10} {'random':>10} "
          f"{'bound':>10}  unit")
    rows = []
    for i, name in enumerate(CORRECTED):
        row = {"state": name, "unit": UNITS[i], "sigma": design.sigma[i],
               "offset": design.offset[i], "quantization": design.quantization[i],
               "random": design.random[i], "bound": design.bound[i]}
        rows.append(row)
        print(f"{name:<6} {row['sigma']:>10.3g} {row['offset']:>10.3g} "
              f"{row['quantization']:>10.3g} {row['random']:>10.3g} {row['bound']:>10.3g}  "
              f"{row['unit']}")
    if target:
        target.write(json_text({"sample_time": design.sample_time, "states": rows,
                                "gains": {"rows": list(CORRECTED), "columns": list(READINGS),
                                          "values": list(design.gains)}}))
    return 0
