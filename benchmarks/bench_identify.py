"""Identification against a ground truth the bench controls, and the twin on a held-out run.

1. Every parameter ``identify`` estimates is moved 20-50 % away from the emulator's default
   (alternately up and down; integers by at least one step).
2. The identification scenarios run on the emulator with that plant; ``identify`` reads their
   traffic logs.
3. Each estimate is compared with the truth; ``twin`` replays a held-out run (the paper's
   scenario) with the identified plant.

    python benchmarks/bench_identify.py [--out DIR]

Prints the error of every parameter, the series stiffness and damping of plate and
flexion's transmission, and the twin's NRMSE with the true plant
(its floor) and with the identified one. The sensor offsets, their drifts and the gravity
orientation are judged absolutely (their truth can be near zero): abduction's offset within
``OFFSET_BOUND_HALF_WIDTHS`` of its 95 % interval's half-widths, the others within the interval.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_emulator.params import PlantParams, load_plant_params  # noqa: E402
from hil_bench.bus.logdata import read_cycles  # noqa: E402
from hil_bench.experiments import twin  # noqa: E402
from hil_bench.experiments.identify import (  # noqa: E402
    ABSOLUTE_KEYS,
    OFFSET_BOUND_HALF_WIDTHS,
    identify,
    perturbed,
)
from hil_bench.run.runner import RunOptions, run_scenario  # noqa: E402
from hil_bench.scenario.schema import load_scenario  # noqa: E402

#: Noise-level parameters: 20 % (the issue's bound), the rest 10 %.
NOISE = {"sensors.torque_noise_sigma_nmm", "sensors.torque_cutoff_hz"}
#: Judged within OFFSET_BOUND_HALF_WIDTHS of its interval's half-widths (flexion's offset, whose
#: interval is wide, within the interval, as the other absolute ones).
OFFSETS = {"sensors.torque_offset1_nmm"}
#: The plate's stiffness and damping, for the series pair's truth.
SERIES_KE, SERIES_DE = "plate.stiffness_nmm_per_deg", "plate.damping_nmm_s_per_deg"
SCENARIOS = (
    "identification_friction",
    "identification_dynamics",
    "identification_contact",
    "identification_stribeck",
)


def get(d: dict[str, Any], key: str) -> Any:
    for p in key.split("."):
        d = d[p]
    return d


def record(plant: PlantParams, names: tuple[str, ...], out: Path) -> list[Path]:
    logs = []
    for name in names:
        sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
        keep = sc.plant.plate.model_dump()
        d = plant.model_dump()
        d["plate"] = {
            **keep,
            **{k: v for k, v in d["plate"].items() if k != "enabled"},
            "enabled": keep["enabled"],
        }
        sc = sc.model_copy(update={"plant": load_plant_params(d)})
        r = run_scenario(sc, RunOptions(out_dir=out / name, recording=False))
        if r.report.aborted:
            raise SystemExit(f"{name} aborted on the truth plant: {r.report.abort_reason}")
        logs.append(out / name / "traffic.log")
    return logs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench-identify-"))
    base = load_scenario(ROOT / "scenarios" / "glass_plate_contact.yaml").plant
    probe = identify(read_cycles(record(base, SCENARIOS, out / "probe")), base)
    keys = [e.key for e in probe.estimates]
    truth = perturbed(base, keys)
    logs = record(truth, SCENARIOS, out / "truth")
    data = read_cycles(logs)
    t0, c0 = time.perf_counter(), time.process_time()
    ident = identify(data, base)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    td = truth.model_dump()
    print(
        f"identify: {data.cycles} cycles ({data.cycles * data.period_s:.1f} s of log) "
        f"in {wall:.2f} s wall, {cpu:.2f} s CPU"
    )
    print(f"{'parameter':46s} {'truth':>10s} {'identified':>10s} {'error':>8s}  verdict")
    bad = 0
    for e in ident.estimates:
        tv = get(td, e.key)
        if not e.identified:
            print(f"{e.key:46s} {tv:10.4g} {'–':>10s} {'':>8s}  not identified: {e.why}")
            continue
        if e.key in ABSOLUTE_KEYS:
            half = (e.ci_high - e.ci_low) / 2.0
            if e.key in OFFSETS:
                ok = abs(e.value - tv) <= OFFSET_BOUND_HALF_WIDTHS * half
            else:
                ok = e.ci_low <= tv <= e.ci_high
            err = f"{e.value - tv:+.3g} (±{half:.2g})"
        else:
            rel = (e.value - tv) / tv if tv else math.inf
            ok = abs(rel) <= (0.2 if e.key in NOISE else 0.1)
            err = f"{rel * 100:+.1f} %"
        bad += not ok
        print(f"{e.key:46s} {tv:10.4g} {e.value:10.4g} {err:>8s}  {'ok' if ok else 'OUTSIDE'}")
    kt, ke = (get(td, k) for k in ("transmission.flexion_stiffness_nmm_per_deg", SERIES_KE))
    dt, de = (get(td, k) for k in ("transmission.damping_nmm_s_per_deg", SERIES_DE))
    series_true = {
        "stiffness": 1.0 / (1.0 / ke + 1.0 / kt),
        "damping": (dt * ke**2 + de * kt**2) / (kt + ke) ** 2,
    }
    for name, est in ident.series.items():
        rel = (est.value - series_true[name]) / series_true[name]
        ok = abs(rel) <= 0.1
        bad += est.identified and not ok
        verdict = ("ok" if ok else "OUTSIDE") if est.identified else "shown, not written"
        print(
            f"{'series ' + name + ' plate + transmission':46s} {series_true[name]:10.4g} "
            f"{est.value:10.4g} {rel * 100:+7.1f} %  {verdict} "
            f"(95 % {est.ci_low:.4g} .. {est.ci_high:.4g})"
        )
    held_out = record(truth, ("glass_plate_contact",), out / "held-out")
    pdata = read_cycles(held_out)
    plant = twin.merge_plant(base, ident.plant_mapping())
    for label, p in (("the truth (the twin's floor)", truth), ("the identified plant", plant)):
        noise = twin.recorded_noise_sd_nmm(p, pdata.period_s)
        rep = twin.compare(pdata, twin.predict(pdata, p), noise)
        print(f"twin on the held-out glass_plate_contact run, {label}:")
        for name, s in rep.signals.items():
            print(
                f"  {name:18s} NRMSE {s.nrmse * 100:6.2f} %  "
                f"(own range {s.nrmse_own_range * 100:6.2f} %, raw RMSE {s.rmse:.4g}, "
                f"noise {s.noise_sd:.3g}, max error {s.max_error:.4g} {s.unit})"
            )
    print(f"{bad} identified parameter(s) outside their bound; logs in {out}")


if __name__ == "__main__":
    main()
