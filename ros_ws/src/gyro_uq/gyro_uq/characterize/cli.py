"""``gyro_characterize``: the virtual IEEE 952/1431 test bench on the command line (offline and live modes)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from gyro_sim.device import Device
from gyro_uq.characterize.allan_deviation import check_record
from gyro_uq.characterize.device_under_test import load_bench_device
from gyro_uq.characterize.errors import CharacterizationError, LiveRunError
from gyro_uq.characterize.runner import FULL, QUICK, Characterization, Settings, characterize, write_outputs
from gyro_uq.parallel import ClusterError, ClusterSettings, add_cluster_arguments, cluster_from_arguments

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
live mode (--live [--namespace NS]): the same procedures on a running gyro_sim node over DDS, seen from
  outside. Start the node with -p use_sim_time:=true, -p input_source:=vector3_stamped (or imu) and the
  device (-p device:=<the --device>); the bench publishes /clock itself (as fast as the node answers),
  plays the input into angular_velocity_in and records NS/imu/data and imu/data_raw (NS default: the first
  namespace publishing imu/data). --device is the specification the datasheet compares with. Figures
  whose stimulus the node cannot take are "not measured live" with the reason: turn-on (no turn_on_seed
  parameter), tumble (input_source not imu), temperature (no temperature parameter, or temperature_source
  topic), cross-axis (always: the node is single-axis). A missing output sample or an input that reached
  the node late stops the run (exit 1). --timeout S: discovery and each lockstep step (default 5 s).
exit codes: 0 done, 1 a live run that lost a sample, 2 bad input (unknown device, record too short, a
bad value found in a task, an unreachable --scheduler, no node publishing imu/data in NS, a node not set
up for the live bench)."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gyro_characterize",
        description="Characterise an emulated gyroscope as a lab would and write its datasheet and Kalibr file.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--device", required=True, help="preset name or device/Kalibr YAML file")
    parser.add_argument("--devices", type=int, default=1, help="number of devices N (population; default 1)")
    parser.add_argument("--seed", type=int, help="population seed (default 0; offline only: a node has its own)")
    parser.add_argument("--quick", action="store_true", help="short records and tables (tests, populations)")
    parser.add_argument("--out", type=Path, default=Path("characterization"), help="output directory")
    parser.add_argument("--allan-duration", type=float, help="static record for the Allan deviation [s]")
    parser.add_argument("--tau-max", type=float, help="longest Allan τ [s] (default: record/3)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--live", action="store_true", help="black-box mode: characterise one device of a running gyro_sim node"
    )
    parser.add_argument(
        "--namespace", help="--live: the device's topic namespace, e.g. / or /gyro_003 (default: the first found)"
    )
    parser.add_argument(
        "--timeout", type=float, help="--live: seconds to wait for discovery and for each step (default 5)"
    )
    add_cluster_arguments(parser)
    return parser


def _offline(
    args: argparse.Namespace, device: Device, settings: Settings, cluster: ClusterSettings
) -> Characterization:
    from tqdm import tqdm

    if args.devices < 1:
        raise CharacterizationError(f"--devices {args.devices}; allowed: >= 1")
    seed = 0 if args.seed is None else args.seed
    total = settings.samples(device.output_rate, 0.2) * args.devices
    with tqdm(total=total, unit="sample", unit_scale=True, disable=args.no_progress, file=sys.stderr) as bar:
        return characterize(device, args.devices, seed, settings, progress=bar.update, cluster=cluster)


def _live(args: argparse.Namespace, device: Device, settings: Settings) -> tuple[Characterization, str]:
    from tqdm import tqdm

    from gyro_sim.naming import IMU_DATA
    from gyro_uq.characterize.live import LiveDeviceUnderTest
    from gyro_uq.characterize.runner import characterize_device

    if args.devices != 1:
        raise CharacterizationError(f"--devices {args.devices} with --live; allowed: 1 (the node's device at NS)")
    if args.seed is not None:
        raise CharacterizationError("--seed with --live: the node's own seed parameter draws its device; omit --seed")
    if args.workers != 1 or args.scheduler is not None or args.task_instances is not None:
        raise CharacterizationError("--workers, --scheduler and --task-instances belong to the offline bench")
    with LiveDeviceUnderTest(device, args.namespace, timeout=5.0 if args.timeout is None else args.timeout) as dut:
        composition = (
            f"Black box: the gyro_sim node {dut.target.node}, device namespace {dut.target.namespace}, over DDS; "
            "the bench drives its /clock in lockstep and samples the input at the node's integration-step midpoints."
        )
        total = settings.samples(device.output_rate, 0.2)
        with tqdm(total=total, unit="sample", unit_scale=True, disable=args.no_progress, file=sys.stderr) as bar:

            def advance(samples: int) -> None:
                bar.update(samples)

            result = characterize_device(
                dut,
                settings,
                seed=int(dut.parameters["seed"]),
                progress=advance,
                mode="live",
                composition=composition,
                context=dut.describe(),
            )
        return result, dut.target.topic(IMU_DATA)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the bench; returns the exit code (2 for bad input, with the reason on stderr)."""
    args = _parser().parse_args(argv)
    try:
        if not args.live and (args.namespace is not None or args.timeout is not None):
            raise CharacterizationError("--namespace and --timeout belong to --live; add --live or drop them")
        cluster = cluster_from_arguments(args)
        device = load_bench_device(args.device)
        settings = QUICK if args.quick else FULL
        if args.allan_duration is not None:
            settings = dataclasses.replace(settings, allan_duration=args.allan_duration)
        if args.tau_max is not None:
            settings = dataclasses.replace(settings, tau_max=args.tau_max)
        check_record(settings.allan_duration, settings.tau_max or settings.allan_duration / 3.0)
        if args.live:
            result, topic = _live(args, device, settings)
            write_outputs(result, args.out, rostopic=topic)
        else:
            write_outputs(_offline(args, device, settings, cluster), args.out)
    except (ValueError, ClusterError) as error:
        # CharacterizationError is a ValueError; a task's error on Dask is re-raised as itself, so the
        # message is the one a single-process run prints.
        print(f"gyro_characterize: error: {error}", file=sys.stderr)
        return 2
    except LiveRunError as error:
        print(f"gyro_characterize: live run failed: {error}", file=sys.stderr)
        return 1
    print(f"gyro_characterize: wrote {args.out}/datasheet.md, datasheet.json, imu.yaml and plots")
    return 0
