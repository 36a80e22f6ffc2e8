"""Types of the optional C extension ``camoptics.radiometry._radc`` (radiometry/_radc.c).

``decode(stream, lengths, values, curve, out, height, width)`` decodes a Kodak RADC stream into
``out`` (a writable buffer of height x width uint16) and returns 0, 1 (the stream ended early)
or 2 (a quantiser of 0).
"""

from typing_extensions import Buffer

def decode(
    stream: Buffer, lengths: Buffer, values: Buffer, curve: Buffer, out: Buffer, height: int, width: int, /
) -> int: ...
