"""One torchvision / kornia PhysicalFog shared by threads (a thread-pool loader, a server): each
call must use its own depth. The depth given to ``forward`` was kept on the instance for the
framework's later hooks; another thread's call could overwrite it (135 of 1200 concurrent kornia
calls returned the image fogged with another call's depth, silently)."""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor

import pytest

torch = pytest.importorskip("torch")


def _hammer(fog, call, n_threads=4, n_calls=150):
    img = torch.full((1, 3, 16, 16), 60 / 255)
    depths = [torch.full((1, 1, 16, 16), 5.0 + 40 * i) for i in range(n_threads)]
    ref = [call(fog, img, d) for d in depths]
    assert all(not torch.equal(ref[0], r) for r in ref[1:])  # the depths give different images
    wrong = []

    def worker(i):
        for _ in range(n_calls):
            out = call(fog, img, depths[i])
            if not torch.equal(out, ref[i]):
                wrong.append(i)

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads often: the race showed at the default too
    try:
        with ThreadPoolExecutor(n_threads) as ex:
            list(ex.map(worker, range(n_threads)))
    finally:
        sys.setswitchinterval(old)
    assert not wrong, f"{len(wrong)} of {n_threads * n_calls} calls used another call's depth"


def test_kornia_fog_shared_by_threads():
    pytest.importorskip("kornia")
    from fogsim.integrations.kornia import PhysicalFog

    fog = PhysicalFog(beta=0.02, depth_type="distance", p=1.0, airlight=1.0)
    _hammer(fog, lambda f, img, d: f(img, depth=d))


def test_torchvision_fog_shared_by_threads():
    pytest.importorskip("torchvision")
    from fogsim.integrations.torchvision import Depth, PhysicalFog

    fog = PhysicalFog(beta=0.02, depth_type="distance", p=1.0, airlight=1.0)
    _hammer(fog, lambda f, img, d: f({"image": img, "depth": Depth(d)})["image"])
