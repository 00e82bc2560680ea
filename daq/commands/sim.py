"""`rig sim`: run a scene through the rig model offline and write the log layout."""
from __future__ import annotations

import argparse
from pathlib import Path

from tqdm import tqdm

from daq.layout import LogContents, LogWriter
from mock_hw.model import Simulator, load_scene

HELP = "simulate a scene offline into an HDF5 log (with truth)"

BLOCK_ROWS = 65536


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=Path, help="scene TOML file")
    p.add_argument("-o", "--output", type=Path, required=True, help="output HDF5 log")
    p.add_argument("--duration", type=float, metavar="S", help="override the scene's duration_s")
    p.add_argument("--seed", type=int, metavar="N", help="override the scene's seed")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--compress", action="store_true", help="gzip-compress the datasets (slower)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def simulate_to_log(scene, output: Path, *, overwrite: bool = False, compress: bool = False,
                    progress: bool = True) -> int:
    """Write the whole scene to `output`; returns the number of samples."""
    sim = Simulator(scene)
    block = sim.next_block(BLOCK_ROWS)  # a scene the model cannot compute fails before the file exists
    attrs = {"scene": scene.to_dict(), "rig": sim.rig_info().to_dict()}
    contents = LogContents(truth=True, reference=True)
    with LogWriter(output, source="sim", attrs=attrs, contents=contents, overwrite=overwrite,
                   compression="gzip" if compress else None, chunk_rows=BLOCK_ROWS,
                   flush_interval_s=float("inf")) as log, \
            tqdm(total=scene.duration_s, unit="s", unit_scale=True, disable=None if progress else True,
                 desc=f"sim {output.name}", leave=False) as bar:
        while True:
            log.append(block.samples)
            log.append_truth(block.truth_accel_m_s2, block.truth_omega_rad_s)
            log.append_reference(block.fixed_accel_m_s2)
            if len(block.samples):
                bar.n = min(float(block.samples.t_s[-1]), scene.duration_s)
                bar.refresh()
            if len(block.samples) < BLOCK_ROWS:
                break
            block = sim.next_block(BLOCK_ROWS)
        return log.n_samples


def run(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene).with_overrides(duration_s=args.duration, seed=args.seed)
    n = simulate_to_log(scene, args.output, overwrite=args.overwrite, compress=args.compress,
                        progress=not args.quiet)
    print(f"{args.output}: {n} samples, {scene.duration_s:g} s simulated")
    return 0
