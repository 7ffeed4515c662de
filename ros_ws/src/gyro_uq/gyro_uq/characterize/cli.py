"""``gyro_characterize``: the virtual IEEE 952/1431 test bench on the command line (offline mode)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from gyro_uq.characterize.device_under_test import load_bench_device
from gyro_uq.characterize.errors import CharacterizationError
from gyro_uq.characterize.runner import FULL, QUICK, characterize, write_outputs
from gyro_uq.parallel import ClusterError, add_cluster_arguments, cluster_from_arguments

__all__ = ["main"]

_EPILOG = """procedures (each writes a plot; the figures go into datasheet.md/.json):
  allan        IEEE 952 Allan deviation of a static record (2 h; --quick 20 min): N read at τ = 1 s on the
               −1/2 line, B = floor/0.664 with the τ where it sits, K at τ = 3 s on the +1/2 line, from a
               weighted fit of the four-term model; 95 % intervals from the independent clusters (EDF).
  scale factor IEEE 1431 stepped rate table over ±95 % of full scale: least-squares scale factor,
               nonlinearity (ppm FS, best-fit line), asymmetry; the same for the raw channel.
  bias         in-run bias at rest; turn-on repeatability over K starts (turn_on_seed) of the same devices.
  bandwidth    sine sweep: gain and phase vs frequency, −3 dB bandwidth, group delay, against the
               model's rate_response.
  tumble       static ±1 g along x, y, z: g-sensitivity.
  temperature  temperature steps: bias and scale-factor temperature coefficients.
  cross-axis   the devices as triads: rest, then ±10 % FS about x, y, z in turn; response matrix G and
               cross-axis sensitivity C[b,a] = G[b,a]/G[b,b]; largest |C| at most the misalignment's 3σ
               envelope, RMS of the drawn part against misalignment_stddev; matrices in datasheet.json.
outputs: DIR/datasheet.md, datasheet.json, imu.yaml (Kalibr), *.png; with --devices N the population's
mean, std and 95 % interval of every figure. Offline output is reproducible bit for bit for a seed.
cluster: --workers N measures the devices in instance ranges on N local Dask worker processes
(127.0.0.1), --scheduler ADDRESS on an existing Dask cluster, --task-instances K devices per task
(docs/characterize.md, docs/distributed.md). The datasheet is the same, bit for bit, as in one process.
exit codes: 0 done, 2 bad input (unknown device, record too short, --live, a bad value found in a task,
an unreachable --scheduler)."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gyro_characterize",
        description="Characterise an emulated gyroscope as a lab would and write its datasheet and Kalibr file.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--device", required=True, help="preset name or device/Kalibr YAML file")
    parser.add_argument("--devices", type=int, default=1, help="number of devices N (population; default 1)")
    parser.add_argument("--seed", type=int, default=0, help="population seed (default 0)")
    parser.add_argument("--quick", action="store_true", help="short records and tables (tests, populations)")
    parser.add_argument("--out", type=Path, default=Path("characterization"), help="output directory")
    parser.add_argument("--allan-duration", type=float, help="static record for the Allan deviation [s]")
    parser.add_argument("--tau-max", type=float, help="longest Allan τ [s] (default: record/3)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--live",
        action="store_true",
        help="black-box mode against a running gyro_sim node over DDS: NOT YET AVAILABLE (exit 2)",
    )
    parser.add_argument("--namespace", help="node namespace for --live (reserved; not yet available)")
    add_cluster_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the bench; returns the exit code (2 for bad input, with the reason on stderr)."""
    args = _parser().parse_args(argv)
    try:
        if args.live or args.namespace is not None:
            raise CharacterizationError(
                "--live (black-box characterisation of a running node over DDS) is not yet available; "
                "run without --live/--namespace for the offline bench on the physics core"
            )
        if args.devices < 1:
            raise CharacterizationError(f"--devices {args.devices}; allowed: >= 1")
        cluster = cluster_from_arguments(args)
        device = load_bench_device(args.device)
        settings = QUICK if args.quick else FULL
        if args.allan_duration is not None:
            settings = dataclasses.replace(settings, allan_duration=args.allan_duration)
        if args.tau_max is not None:
            settings = dataclasses.replace(settings, tau_max=args.tau_max)
        from tqdm import tqdm

        total = settings.samples(device.output_rate, 0.2) * args.devices
        with tqdm(total=total, unit="sample", unit_scale=True, disable=args.no_progress, file=sys.stderr) as bar:
            result = characterize(device, args.devices, args.seed, settings, progress=bar.update, cluster=cluster)
        write_outputs(result, args.out)
    except (ValueError, ClusterError) as error:
        # CharacterizationError is a ValueError; a task's error on Dask is re-raised as itself, so the
        # message is the one a single-process run prints.
        print(f"gyro_characterize: error: {error}", file=sys.stderr)
        return 2
    print(f"gyro_characterize: wrote {args.out}/datasheet.md, datasheet.json, imu.yaml and plots")
    return 0
