"""CSV of float columns that round-trips every float64 exactly, written fast (vectorised).

Values are written with 17 significant digits ('±d.dddddddddddddddde±ddd'), which identify
every float64 uniquely; NaN and ±inf as Python's repr. Used for the series.csv of
``pitch-sim analyze`` (millions of rows in seconds).
"""

import numpy as np

_GROUPS = np.frombuffer("".join(f"{k:04d}" for k in range(10000)).encode(), np.uint8).reshape(10000, 4)
_SCALE = np.array([np.longdouble(10) ** (k - 16) for k in range(-340, 320)], dtype=np.longdouble)


def format_e17(x):
    """(n, 24) ASCII bytes of x as '±d.dddddddddddddddde±ddd' (17 significant digits, which
    round-trip every float64 exactly; ±0 as ±0.0000000000000000e+000), or None when x has a
NaN or ±inf (see csv_rows).

    Vectorised: the 17-digit integer mantissa is x / 10^(e−16) rounded in extended
    precision (error ≪ half a unit of the 17th digit), digits come from a 4-digit table.
    """
    x = np.asarray(x, np.float64)
    if not np.all(np.isfinite(x)):
        return None
    zero = x == 0
    ax = np.where(zero, 1.0, np.abs(x))
    e = np.floor(np.log10(ax)).astype(np.int64)
    a = ax.astype(np.longdouble)
    m = np.rint(a / _SCALE[e + 340]).astype(np.int64)
    for _ in range(2):  # log10 may be one off next to a power of ten
        fix = (m >= 10 ** 17) | (m < 10 ** 16)
        if not fix.any():
            break
        e[fix] += np.where(m[fix] >= 10 ** 17, 1, -1)
        m[fix] = np.rint(a[fix] / _SCALE[e[fix] + 340]).astype(np.int64)
    m[zero] = 0
    e[zero] = 0
    out = np.empty((x.size, 24), np.uint8)
    out[:, 0] = np.where(np.signbit(x), ord("-"), ord("+"))
    d0 = m // 10 ** 16
    r = m - d0 * 10 ** 16
    out[:, 1] = d0 + 48
    out[:, 2] = ord(".")
    for k, p in enumerate((10 ** 12, 10 ** 8, 10 ** 4)):
        g = r // p
        r -= g * p
        out[:, 3 + 4 * k:7 + 4 * k] = _GROUPS[g]
    out[:, 15:19] = _GROUPS[r]
    out[:, 19] = ord("e")
    out[:, 20] = np.where(e < 0, ord("-"), ord("+"))
    ae = np.abs(e)
    out[:, 21] = ae // 100 + 48
    out[:, 22] = (ae // 10) % 10 + 48
    out[:, 23] = ae % 10 + 48
    return out


def csv_rows(columns):
    """CSV lines (bytes) of equal-length float columns; every value round-trips exactly.

    Columns without NaN/inf are formatted by ``format_e17``; others with repr()."""
    n = len(columns[0])
    cells = []
    for c in columns:
        fixed = format_e17(c)
        if fixed is None:
            text = [repr(v).encode() for v in np.asarray(c, float).tolist()]
            width = max(map(len, text), default=1)
            fixed = np.frombuffer(b"".join(t.ljust(width, b"\0") for t in text), np.uint8).reshape(n, width)
        cells.append(fixed)
        cells.append(np.full((n, 1), ord(","), np.uint8))
    cells[-1] = np.full((n, 1), ord("\n"), np.uint8)
    mat = np.concatenate(cells, axis=1)
    return mat.tobytes() if mat.all() else mat[mat != 0].tobytes()
