"""dms: encode, decode and stream dynamic mesh sequences (animated triangle meshes).

Positions are numpy arrays of shape (frames, vertices, 3), float32; faces (triangles, 3),
uint32. Every error is a :class:`DmsError` (a ``ValueError``) naming what is wrong.

>>> import numpy as np, dms
>>> t = np.linspace(0, 1, 24, dtype=np.float32)
>>> base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float32)
>>> positions = base[None, :, :] + t[:, None, None] * np.array([0, 0, 1], np.float32)
>>> faces = np.array([[0, 1, 2], [1, 3, 2]], np.uint32)
>>> data = dms.encode(positions, faces)
>>> back, f = dms.decode(data)
>>> back.shape, bool(abs(back - positions).max() < 1e-3)
((24, 4, 3), True)
"""

from ._dms import DmsError, ProgressiveDecoder, decode, encode, read, write

__all__ = ["DmsError", "ProgressiveDecoder", "decode", "encode", "read", "write"]
