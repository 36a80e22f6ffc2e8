from typing import Any

def joint_hist(a: Any, b: Any, mask: Any | None, channels: int, out: Any) -> None: ...
def sampler_weights(
    levels: Any, itemsize: int, obs: Any, cand: Any, P: int, n: int, C: int, c: int, n_bins: int, L: int,
    counts: Any, p: Any,
) -> None: ...
