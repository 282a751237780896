"""Damage done to a real MCAP log, for the fuzz test and bench/fuzz.py.

``records(data)`` lists the top-level records of an intact log (offset, opcode, length);
each mutation takes the log's bytes and a few numbers (drawn by hypothesis or a random
generator) and returns damaged bytes. ``KINDS`` names them all.
"""

import struct

MAGIC = b"\x89MCAP0\r\n"
HUGE = (2 ** 63, 2 ** 64 - 1, 2 ** 32, 2 ** 40 + 7)


def records(data):
    """[(offset, opcode, length)] of an intact log's top-level records, footer included."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data) - len(MAGIC):
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        out.append((pos, opcode, length))
        pos += 9 + length
    return out


def bit_flip(data, layout, a, b, c):
    """Flip bit c % 8 of byte a % len."""
    out = bytearray(data)
    out[a % len(data)] ^= 1 << (c % 8)
    return bytes(out)


def bit_flips(data, layout, a, b, c):
    """Flip 2–9 bits at positions spread from a."""
    out = bytearray(data)
    for k in range(2 + b % 8):
        out[(a + k * (c + 1) * 7919) % len(data)] ^= 1 << ((c + k) % 8)
    return bytes(out)


def truncate(data, layout, a, b, c):
    """Keep the first a % len bytes."""
    return data[:a % len(data)]


def truncate_in_record(data, layout, a, b, c):
    """Cut inside record a (at b % its size)."""
    pos, _, length = layout[a % len(layout)]
    return data[:pos + b % (9 + length)]


def zero_range(data, layout, a, b, c):
    """Zero 1–4096 bytes from a."""
    start = a % len(data)
    out = bytearray(data)
    n = 1 + b % 4096
    out[start:start + n] = bytes(min(n, len(data) - start))
    return bytes(out)


def random_range(data, layout, a, b, c):
    """Overwrite 1–256 bytes from a with bytes derived from c."""
    start = a % len(data)
    n = min(1 + b % 256, len(data) - start)
    filler = bytes((c * 131 + k * 197) % 256 for k in range(n))
    return data[:start] + filler + data[start + n:]


def huge_length(data, layout, a, b, c):
    """Set record a's 8-byte length field (or, for a chunk, its records length) to a huge value."""
    pos, opcode, _ = layout[a % len(layout)]
    value = HUGE[b % len(HUGE)]
    out = bytearray(data)
    if opcode == 0x06 and c % 2:
        (clen,) = struct.unpack_from("<I", data, pos + 9 + 28)
        struct.pack_into("<Q", out, pos + 9 + 32 + clen, value)
    else:
        struct.pack_into("<Q", out, pos + 1, value)
    return bytes(out)


def duplicate_record(data, layout, a, b, c):
    """Insert a copy of record a before record b."""
    pos, _, length = layout[a % len(layout)]
    at = layout[b % len(layout)][0]
    return data[:at] + data[pos:pos + 9 + length] + data[at:]


def splice_records(data, layout, a, b, c):
    """Move record a to before record b."""
    pos, _, length = layout[a % len(layout)]
    piece = data[pos:pos + 9 + length]
    rest = data[:pos] + data[pos + 9 + length:]
    at = min(layout[b % len(layout)][0], len(rest))
    return rest[:at] + piece + rest[at:]


def delete_record(data, layout, a, b, c):
    """Remove record a."""
    pos, _, length = layout[a % len(layout)]
    return data[:pos] + data[pos + 9 + length:]


def append_garbage(data, layout, a, b, c):
    """Append 1–4096 bytes (zeros, a copy of the log's start, or a byte pattern)."""
    n = 1 + a % 4096
    kind = b % 3
    tail = bytes(n) if kind == 0 else data[:n] if kind == 1 else bytes((c + 7 * k) % 256 for k in range(n))
    return data + tail


KINDS = {f.__name__: f for f in (bit_flip, bit_flips, truncate, truncate_in_record, zero_range, random_range,
                                 huge_length, duplicate_record, splice_records, delete_record, append_garbage)}


def mutate(data, layout, kind, a, b, c):
    """``KINDS[kind]`` applied to ``data``."""
    return KINDS[kind](data, layout, a, b, c)
