"""Hashes of the pipeline's outputs, to show that a change which should move nothing moves nothing.

For each scene it runs :func:`skeletrack.pipeline.reconstruct` (defaults: guided association,
tracking, refinement) and hashes, separately:

- ``per_frame``: every frame's result (skeletons, joint statuses, labels, swaps, reprojection
  errors, inlier counts, observations), collected through ``on_frame``;
- ``tracks``: every track's id, frames and joints, before refinement (``--no-refine`` run) and
  after (``refined``);
- ``assignments``: the 2D poses' track ids and swap flags;
- ``stream``: what :func:`skeletrack.pipeline.stream` releases (frames, ids, joints);
- ``chunked``: the tracks of a run in chunks of 40 frames in this process (``--no-refine``).

Scenes: Shelf (real OpenPose detections; needs ``DATA_DIR``), the ``lab``, ``pitch`` and ``table1``
presets (seed 0; table1 with 4 people and 8 cameras). Run it before and after a change and compare
the printed lines (``--json FILE`` writes them too). ``--set STAGE.KEY=VALUE`` runs every
scene with that parameter changed (``--set tracking.link_rule=speed``: the paper's link rule, to
show that a change to the predicted rule moves nothing under the speed rule)::

    python benchmarks/output_hashes.py [DATA_DIR] [--json FILE] [--scenes lab,pitch] [--set STAGE.KEY=VALUE]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time

import numpy as np

from _common import machine, read_shelf, source_state
from skeletrack.config import Config, apply_overrides
from skeletrack.execution import ChunkParams
from skeletrack.pipeline import reconstruct, stream
from skeletrack.synthetic import make_scene


def _update(h, *arrays) -> None:
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())


def frame_hash(results) -> str:
    h = hashlib.sha256()
    for r in results:
        _update(h, np.array([r.frame]), r.points, r.status, r.reproj_px, r.views, r.obs_px, r.obs_conf)
        for lab in r.labels:
            _update(h, lab)
        for s in r.swapped or ():
            _update(h, s)
    return h.hexdigest()[:16]


def tracks_hash(tracks) -> str:
    h = hashlib.sha256()
    for t in tracks:
        _update(h, np.array([t.id]), t.frames, t.points)
    return h.hexdigest()[:16]


def assignments_hash(rec) -> str:
    h = hashlib.sha256()
    _update(h, rec.assignments, rec.swapped, np.asarray(rec.frames))
    return h.hexdigest()[:16]


def stream_hash(seq, config) -> str:
    h = hashlib.sha256()
    for done in stream(seq, config):
        _update(h, np.array([done.frame]), done.ids, done.points, done.measured)
    return h.hexdigest()[:16]


def scenes(data_dir, names):
    for name in names:
        if name == "shelf":
            if data_dir is None:
                print("shelf: skipped (no DATA_DIR)", file=sys.stderr)
                continue
            yield name, read_shelf(data_dir)
        elif name == "table1":
            yield name, make_scene("table1", seed=0, people=4, cameras=8).detections
        else:
            yield name, make_scene(name, seed=0).detections


class _InProcess:
    """An executor that runs each task at once, here (the chunked code path without processes)."""

    def submit(self, fn, *args):
        value = fn(*args)
        return type("Done", (), {"result": lambda self: value})()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data_dir", nargs="?", help="the shared data folder (holds shelf/4da)")
    ap.add_argument("--scenes", default="shelf,lab,pitch,table1")
    ap.add_argument("--json", metavar="FILE", help="also write the hashes as JSON")
    ap.add_argument("--set", metavar="STAGE.KEY=VALUE", action="append", default=[],
                    help="run with this parameter changed (repeatable)")
    args = ap.parse_args(argv)
    print(f"# {machine()}; {source_state()}" + (f"; --set {' '.join(args.set)}" if args.set else ""))
    base = apply_overrides(Config(), args.set)
    plain_config = apply_overrides(base, ["refinement.enabled=false"])
    out = {}
    for name, seq in scenes(args.data_dir, args.scenes.split(",")):
        t0 = time.perf_counter()
        plain: list = []
        rec_plain = reconstruct(seq, plain_config, on_frame=plain.append)
        rec = reconstruct(seq, base)
        row = {"per_frame": frame_hash(plain), "tracks": tracks_hash(rec_plain.tracks),
               "refined": tracks_hash(rec.tracks), "assignments": assignments_hash(rec),
               "stream": stream_hash(seq, base)}
        chunked = reconstruct(seq, plain_config,
                              chunks=ChunkParams(chunk_frames=40), checkpoint=None, executor=_InProcess())
        row["chunked"] = tracks_hash(chunked.tracks)
        out[name] = row
        print(f"{name:7s} " + " ".join(f"{k}={v}" for k, v in row.items()) + f"  ({time.perf_counter() - t0:.0f} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
