"""Derive NCAR RAF layouts from the shipped 1-Hz GV file, for the importer's tests (written into
tmp_path; nothing binary is committed).

High rate: a variable goes to ``(Time, spsN)`` by mean-preserving interpolation: within record i
the N samples are x_i + (j - (N-1)/2)/N * s_i, s_i the central difference of the 1-Hz series per
second (angles unwrapped first). Their mean over the record is exactly x_i, which is what nimbus's
1-Hz value is (the mean of the second starting at Time_i), so averaging a high-rate result back to
1 s must give the 1-Hz result up to what the estimator's nonlinearity and the finer rates make of
the within-second slopes.
"""

from __future__ import annotations

import os

import netCDF4
import numpy as np
from scipy.io import netcdf_file

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
DATA = os.path.join(ROOT, "..", "shared", "data")
GV = os.path.join(DATA, "ncar-gv-rafdata.nc")
NIMBUS = os.path.join(DATA, "ncar-nimbus", "IDEAS-4rf02-expected.nc")

ANGLES = {"THDG", "WDC"}  # unwrapped through 360 deg before interpolation


def read_file(path=GV):
    """{name: (dims, values, attrs)} and the global attributes of a netCDF file (netCDF4, no masking)."""
    with netCDF4.Dataset(path) as f:
        f.set_auto_maskandscale(False)
        var = {
            k: (v.dimensions, np.array(v[:]), {a: v.getncattr(a) for a in v.ncattrs()})
            for k, v in f.variables.items()
        }
        gattrs = {a: f.getncattr(a) for a in f.ncattrs()}
    return var, gattrs


def upsample(x, n, angle=False):
    """(records,) -> (records, n), the record means kept exactly (module docstring)."""
    x = np.asarray(x, dtype=float)
    if angle:
        x = np.degrees(np.unwrap(np.radians(x)))
    s = np.gradient(x)
    k = (np.arange(n) - (n - 1) / 2.0) / n
    y = x[:, None] + s[:, None] * k[None, :]
    return np.mod(y, 360.0) if angle else y


def derive(rates=None, default_rate=1, rename=None, drop=(), units=None, records=None, src=GV):
    """{name: (dims, values, attrs)}: the source's variables at ``rates`` (name -> samples per second;
    others at ``default_rate``; Time stays 1-D), renamed, dropped, with unit changes
    (``units``: name -> (units attribute, factor, offset), applied to the values)."""
    var, gattrs = read_file(src)
    rates, rename, units = rates or {}, rename or {}, units or {}
    out = {}
    for name, (dims, x, attrs) in var.items():
        if name in drop:
            continue
        if records is not None:
            x = x[:records]
        attrs = dict(attrs)
        if name != "Time" and dims == ("Time",):
            n = rates.get(name, default_rate)
            if n > 1:
                x = upsample(x, n, angle=name in ANGLES).astype(x.dtype)
                dims = ("Time", f"sps{n}")
            elif n == -1:  # (Time, sps1)
                x, dims = x[:, None], ("Time", "sps1")
        if name in units:
            u, factor, offset = units[name]
            x = (np.asarray(x, dtype=float) * factor + offset).astype(x.dtype)
            attrs["units"] = u
        out[rename.get(name, name)] = (dims, x, attrs)
    return out, gattrs


def write(path, var, gattrs=None, fmt="NETCDF3_CLASSIC", dim_sizes=None):
    """Write {name: (dims, values, attrs)} as a netCDF file (Time unlimited, spsN of length N unless
    ``dim_sizes`` says otherwise)."""
    dim_sizes = dim_sizes or {}
    sizes = {}
    for dims, x, _ in var.values():
        for i, d in enumerate(dims):
            sizes.setdefault(d, None if d == "Time" else dim_sizes.get(d, np.shape(x)[i]))
    if fmt == "NETCDF3_CLASSIC":
        # scipy's writer lays out the record variables in one pass; netCDF-C writes them record by
        # record, variable by variable (8x slower for nimbus's 479 at 25 Hz); the same file
        with netcdf_file(path, "w", version=1) as f:
            for d, n in sizes.items():
                f.createDimension(d, n)
            for name, (dims, x, attrs) in var.items():
                v = f.createVariable(name, np.asarray(x).dtype, dims)
                for k, a in attrs.items():
                    setattr(v, k, a)
                v[:] = x
            for k, a in (gattrs or {}).items():
                setattr(f, k, a)
        return str(path)
    with netCDF4.Dataset(path, "w", format=fmt) as f:
        f.set_auto_maskandscale(False)
        for d, n in sizes.items():
            f.createDimension(d, n)
        # every definition first, then the data: each return to define mode moves the data
        made = []
        for name, (dims, x, attrs) in var.items():
            v = f.createVariable(name, np.asarray(x).dtype, dims, fill_value=attrs.get("_FillValue"))
            v.setncatts({k: a for k, a in attrs.items() if k != "_FillValue"})
            made.append((v, x))
        if gattrs:
            f.setncatts(gattrs)
        for v, x in made:
            v[:] = x
    return str(path)


def record_means(t_ns, x, t_rec_ns):
    """Mean of ``x`` over each record [Time_i, Time_i + 1 s) (NaN where a record has no sample)."""
    idx = np.searchsorted(t_rec_ns, t_ns, side="right") - 1
    ok = (idx >= 0) & (t_ns < t_rec_ns[np.clip(idx, 0, None)] + 1_000_000_000)
    s = np.bincount(idx[ok], weights=x[ok], minlength=t_rec_ns.size)
    c = np.bincount(idx[ok], minlength=t_rec_ns.size)
    with np.errstate(invalid="ignore"):
        return s / c
