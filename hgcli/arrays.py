"""The numpy array aliases every module types its arrays with (shapes go in docstrings).

One home, so an alias means the same dtype everywhere: ``F64`` float64 (poses, joints,
metres), ``F32`` float32 (hand frames as recorded), ``I64`` int64 (nanosecond times,
indices), ``I32`` int32, ``U8`` uint8 (OpenXR joint flags).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
I64 = NDArray[np.int64]
I32 = NDArray[np.int32]
U8 = NDArray[np.uint8]
