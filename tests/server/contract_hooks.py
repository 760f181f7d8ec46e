"""Schemathesis hooks of the contract fuzz (``tests/server/test_contract_fuzz.py``).

They keep the hardware queue short in CI: a generated acquisition or scan body keeps its
shape but its durations are capped (exposure and dwell at most 5 ms, scans at most 3 x 3
pixels, no settling), so no fuzzed run lasts more than ~50 ms of simulated time.  Only
schema-valid cases are capped: a schema-violating one is refused and never runs.  The
schema's own maxima (100 h, 1000 x 1000) are tried by the test's bounded cases instead
(created, then stopped at once).
"""

from __future__ import annotations

import schemathesis

CAPS = {
    "create_acquisition": {"exposure_s": 0.005},
    "create_scan": {"dwell_time_s": 0.005, "nx": 3, "ny": 3, "settle_time_s": 0.0},
}


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


@schemathesis.hook
def map_case(ctx, case):
    """Cap the durations of schema-valid run bodies (a schema-violating one is refused
    by the daemon and never runs; capping it could make it valid)."""
    caps = CAPS.get(case.operation.definition.raw.get("operationId", ""))
    meta = case.meta
    positive = meta is not None and meta.generation.mode.is_positive
    if caps and positive and isinstance(case.body, dict):
        for name, cap in caps.items():
            if _number(case.body.get(name)) and case.body[name] > cap:
                case.body[name] = cap
    return case
