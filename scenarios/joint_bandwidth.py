"""The joint's frequency response: gain and phase of the angle against a sine reference.

    python scenarios/joint_bandwidth.py [--frequencies 0.05,0.1,...] [--runs 4] [--seed 0]
                                        [--set NAME=VALUE ...]

Each frequency is a run of `sma-joint-sine` (amplitude_deg 10 unless --set) of
`--cycles` periods; the first period is a transient and is skipped. The controller does
not preview the reference here (preview_steps 0 unless --set): this is the closed loop's
own response, not a planned trajectory's. The gain and phase are the first Fourier
coefficient of the angle over the reference (smamuscle.metrics.sine_response); the runs'
complex responses are averaged (gain and phase of the mean response), and the phase is
unwrapped across frequencies. The -3 dB frequency is where the gain first falls below
1/sqrt(2), interpolated in log frequency. Writes out/joint_bandwidth.json and
out/joint_bandwidth.png (the Bode plot).
"""
import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from smamuscle import catalog, metrics
from smamuscle.simulate import simulate

FREQUENCIES_HZ = (0.05, 0.1, 0.2, 0.3, 0.5, 0.8)


def response(frequency_Hz: float, runs: int, seed: int, cycles: float, settings) -> dict:
    """Gain and phase of ``runs`` runs of the sine at ``frequency_Hz``."""
    scenario = catalog.load("sma-joint-sine").with_parameters(preview_steps=0).with_settings(settings)
    scenario = scenario.with_parameters(frequency_Hz=frequency_Hz, sine_cycles=cycles)
    trace = simulate(scenario, seed=seed, runs=range(runs))
    period_steps = 1.0 / (frequency_Hz * trace.metadata["control_period_s"])
    gain, phase = metrics.sine_response(trace.true_output, trace.y_ref, period_steps, math.ceil(period_steps))
    mean = np.mean(gain * np.exp(1j * np.radians(phase)))      # the runs' mean response, phase wraps included
    return {"frequency_Hz": frequency_Hz, "gain": float(abs(mean)), "gain_dB": 20 * math.log10(abs(mean)),
            "phase_deg": float(np.degrees(np.angle(mean))), "rms_error_deg": float(trace.rms_error().mean()),
            "gains": gain.tolist(), "phases_deg": phase.tolist()}


def minus_3dB_Hz(rows: list[dict]) -> float | None:
    """The first frequency where the gain crosses -3 dB, interpolated in log f; None if it never does."""
    for below, above in zip(rows, rows[1:]):
        if below["gain_dB"] >= -3.0 > above["gain_dB"]:
            x = (-3.0 - below["gain_dB"]) / (above["gain_dB"] - below["gain_dB"])
            low, high = below["frequency_Hz"], above["frequency_Hz"]
            return float(low * (high / low) ** x)
    return None


def bode(rows: list[dict], corner: float | None, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    f = [r["frequency_Hz"] for r in rows]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, layout="constrained")
    top.semilogx(f, [r["gain_dB"] for r in rows], "o-")
    top.axhline(-3.0, color="k", ls="--", lw=1, label="-3 dB")
    if corner:
        top.axvline(corner, color="C3", lw=1, label=f"-3 dB at {corner:.2f} Hz")
    top.set_ylabel("gain (dB)")
    top.legend()
    bottom.semilogx(f, [r["phase_deg"] for r in rows], "o-")
    bottom.set_ylabel("phase (deg)")
    bottom.set_xlabel("frequency (Hz)")
    top.set_title("sma-joint-sine: joint angle / reference")
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frequencies", default=",".join(map(str, FREQUENCIES_HZ)),
                        help="comma-separated frequencies in Hz, rising")
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cycles", type=float, default=4.0, help="periods per frequency (the first is skipped)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = parser.parse_args()
    try:
        frequencies = [float(f) for f in args.frequencies.split(",")]
    except ValueError:
        parser.error(f"--frequencies must be numbers separated by commas, got {args.frequencies!r}")
    if args.runs < 1 or args.seed < 0 or args.cycles < 2 or frequencies != sorted(frequencies):
        parser.error("--runs must be >= 1, --seed >= 0, --cycles >= 2 and --frequencies rising")
    out = Path("out")
    out.mkdir(exist_ok=True)
    rows = []
    for f in frequencies:
        rows.append(response(f, args.runs, args.seed, args.cycles, args.set))
        print(f"{f:g} Hz done", file=sys.stderr, flush=True)
    unwrapped = np.degrees(np.unwrap(np.radians([r["phase_deg"] for r in rows])))    # a lag past 180° stays a lag
    print("| frequency (Hz) | gain (dB) | phase (deg) | RMS error (deg) |")
    print("|---|---|---|---|")
    for r, phase in zip(rows, unwrapped):
        r["phase_deg"] = float(phase)
        print(f"| {r['frequency_Hz']:g} | {r['gain_dB']:.2f} | {phase:.0f} | {r['rms_error_deg']:.2f} |")
    corner = minus_3dB_Hz(rows)
    print(f"-3 dB frequency: {f'{corner:.3f} Hz' if corner else 'not within the sweep'}")
    (out / "joint_bandwidth.json").write_text(json.dumps({"runs": args.runs, "seed": args.seed, "settings": args.set,
                                                          "minus_3dB_Hz": corner, "rows": rows}, indent=1))
    bode(rows, corner, out / "joint_bandwidth.png")
    print("wrote out/joint_bandwidth.json and out/joint_bandwidth.png")
