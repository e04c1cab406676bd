"""particles.xdmf: an XDMF 2 description of a run folder's snapshots, for ParaView, VisIt and VTK.

One temporal collection of particle clouds (Polyvertex topology), one grid per snapshots/snap_<step>.h5
at its time, pointing into the HDF5 files (no data copied): positions as the geometry (XY in 2D, XYZ
in 3D) and every snapshot dataset as a point attribute: scalars (id, rho, temperature, dumbbell_number,
dumbbell_density, Q2, body), vectors (v; Q with one dumbbell per particle, else Q_0, Q_1, ... one per
dumbbell by HDF5 hyperslab) and the conformation tensor as a D x D matrix. Written by the run after
each snapshot (rank 0, atomically: a temporary file renamed over the old one) and by
`python -m parsph xdmf DIR` for an existing folder. Only h5py and the file names are read: the
description is the same for files written by any number of ranks.
"""
from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import escape

import h5py

XDMF_NAME = "particles.xdmf"
# the most dumbbells per particle listed one by one (Q_0 ... ); Q2 holds their mean |Q|^2 in any case
MAX_LISTED_DUMBBELLS = 16


def _item(file, name, shape, dtype):
    kind = "Int" if dtype.kind in "iu" else "Float"
    dims = " ".join(str(n) for n in shape)
    return (f'<DataItem Dimensions="{dims}" NumberType="{kind}" Precision="{dtype.itemsize}" '
            f'Format="HDF">{escape(file)}:/{name}</DataItem>')


def _dumbbell(file, shape, dtype, k):
    """Dumbbell k of Q (N, K, D) as an (N, D) hyperslab."""
    n, K, D = shape
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{n} {D}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 3" Format="XML">0 {k} 0 1 1 1 {n} 1 {D}</DataItem>'
            f'{_item(file, "Q", shape, dtype)}</DataItem>')


def _attribute(name, kind, item):
    return f'    <Attribute Name="{name}" AttributeType="{kind}" Center="Node">{item}</Attribute>'


def _grid(path, folder):
    """The <Grid> of one snapshot file (None if it is incomplete or unreadable: skipped)."""
    rel = os.path.relpath(path, folder)
    try:
        with h5py.File(path, "r") as f:
            if not f.attrs.get("complete", True) or "r" not in f:
                return None
            time, step = float(f.attrs["time"]), int(f.attrs["step"])
            shapes = {k: (f[k].shape, f[k].dtype) for k in f if isinstance(f[k], h5py.Dataset)}
    except (OSError, KeyError):
        return None
    (n, D), rdtype = shapes["r"]
    lines = [f'  <Grid Name="step {step}" GridType="Uniform">', f'   <Time Value="{time!r}"/>',
             f'   <Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1"/>',
             f'   <Geometry GeometryType="{"XY" if D == 2 else "XYZ"}">{_item(rel, "r", (n, D), rdtype)}</Geometry>']
    for name, (shape, dtype) in shapes.items():
        if name == "r":
            continue
        if len(shape) == 1:
            lines.append(_attribute(name, "Scalar", _item(rel, name, shape, dtype)))
        elif name == "Q" and len(shape) == 3:
            for k in range(min(shape[1], MAX_LISTED_DUMBBELLS)):
                lines.append(_attribute(f"Q_{k}", "Vector", _dumbbell(rel, shape, dtype, k)))
        elif len(shape) == 2:
            lines.append(_attribute(name, "Vector", _item(rel, name, shape, dtype)))
        elif len(shape) == 3 and shape[1] == shape[2]:
            lines.append(_attribute(name, "Matrix", _item(rel, name, shape, dtype)))
    lines.append("  </Grid>")
    return time, step, "\n".join(lines)


def snapshot_files(folder):
    """The run folder's snapshots/snap_<step>.h5, in step order (the diagnostic files are left out)."""
    return sorted(Path(folder, "snapshots").glob("snap_*.h5"))


class XdmfDescription:
    """folder/particles.xdmf kept up to date snapshot by snapshot: the folder's snapshots are read once
    (those of earlier runs too, after a restart), then each new one is added, so a long run does not
    reopen every snapshot file at every snapshot."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.grids = {}  # step -> (time, <Grid> text)
        for path in snapshot_files(self.folder):
            self._read(path)

    def _read(self, path):
        grid = _grid(path, self.folder)
        if grid is not None:
            time, step, text = grid
            self.grids[step] = (time, text)

    def add(self, path):
        """Describe the snapshot file `path` too (a rewritten step replaces its old grid), and write."""
        self._read(path)
        return self.write()

    def write(self):
        """Write folder/particles.xdmf; returns its path and the number of snapshots described. Atomic:
        readers see the old or the new file, never a half-written one."""
        body = "\n".join(text for _, (_, text) in sorted(self.grids.items()))
        text = ('<?xml version="1.0" ?>\n<Xdmf Version="2.0">\n <Domain>\n'
                ' <Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
                f'{body}\n </Grid>\n </Domain>\n</Xdmf>\n')
        path = self.folder / XDMF_NAME
        tmp = self.folder / f".{XDMF_NAME}.tmp"
        tmp.write_text(text)
        os.replace(tmp, path)
        return path, len(self.grids)


def write_xdmf(folder):
    """(Re)write folder/particles.xdmf from all of the folder's snapshots; returns its path and the number
    of snapshots described."""
    return XdmfDescription(folder).write()


def main(argv=None):
    """python -m parsph xdmf DIR: (re)write DIR/particles.xdmf."""
    import argparse
    import sys
    p = argparse.ArgumentParser(prog="python -m parsph xdmf", description="(Re)write RUN_DIR/particles.xdmf, the "
                                "XDMF description of the run's snapshots (open it in ParaView or VisIt).")
    p.add_argument("run_dir", help="a run folder (with snapshots/snap_*.h5)")
    args = p.parse_args(argv)
    folder = Path(args.run_dir)
    if not (folder / "snapshots").is_dir():
        print(f"python -m parsph xdmf: {folder} has no snapshots/ folder (is it a parsph run folder?)",
              file=sys.stderr)
        return 2
    path, n = write_xdmf(folder)
    print(f"wrote {path} ({n} snapshot{'s' if n != 1 else ''})")
    return 0
