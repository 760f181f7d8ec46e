"""Schemathesis hooks of the contract fuzz (``tests/server/test_contract_fuzz.py``).

They keep the hardware queue short in CI: a generated acquisition or scan body keeps its
shape but its durations are capped (exposure and dwell at most 5 ms, scans at most 3 x 3
pixels, no settling), so no fuzzed run lasts more than ~50 ms of simulated time.  Values
that are not numbers (the negative cases) pass untouched.  The schema's own maxima
(100 h, 1000 x 1000) are tried by the test's bounded cases instead (created, then
stopped at once).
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
def map_body(ctx, body):
    caps = CAPS.get(ctx.operation.definition.raw.get("operationId", ""))
    if caps and isinstance(body, dict):
        for name, cap in caps.items():
            if _number(body.get(name)) and body[name] > cap:
                body[name] = cap
    return body
