"""The component fit runs its small linear algebra on one BLAS thread, restores the caller's
thread count after, and finds the BLAS library once per process, not once per band
(``threadpool_limits`` re-read every loaded library on each call: 6 ms a band, 20 % of a
0.05 s adaptive probe's CPU, measured).  Deterministic."""

import numpy as np
import threadpoolctl

from fluxprobe.probing import components
from fluxprobe.probing.plan import parse_band
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]


def test_fit_is_single_threaded_and_discovers_the_blas_once(monkeypatch):
    stream = simulate(
        scene_from_dict(
            {
                "exposure_s": 0.02,
                "resolution_s": 4e-12,
                "seed": 3,
                "sources": [
                    {
                        "type": "sinusoids",
                        "dc_cps": 1e5,
                        "tones": [{"frequency_hz": 1000.0, "amplitude_cps": 5e4}],
                    }
                ],
            }
        )
    )
    seen: list[list[int]] = []
    real_extract = components._extract

    def spy(scan, **kw):
        seen.append(_blas_threads())
        return real_extract(scan, **kw)

    made = []
    real_controller = components.ThreadpoolController

    def counting_controller(*a, **kw):
        made.append(1)
        return real_controller(*a, **kw)

    monkeypatch.setattr(components, "_extract", spy)
    monkeypatch.setattr(components, "ThreadpoolController", counting_controller)
    monkeypatch.setattr(components, "_BLAS", [])
    before = _blas_threads()
    assert before, "numpy's BLAS is visible to threadpoolctl"
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        caller = _blas_threads()
        res = fluxrec(stream, [parse_band("0:5000"), parse_band("5000:8000")])
        assert _blas_threads() == caller  # restored for the caller
    assert len(seen) == 2  # one fit per band
    assert all(t and set(t) == {1} for t in seen), seen
    assert len(made) == 1  # discovered once for both bands
    f = np.array([c.frequency for _, c in res.components])
    assert np.min(np.abs(f - 1000.0)) < 1 / 0.02  # the fit itself still works
