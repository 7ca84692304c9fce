"""Benchmark of the localization core: throughput and pose error on a standard trajectory, and
the EKF judged on the real sim.

    python bench/bench_localization.py [--seeds 20] [--repeat 5]
    python bench/bench_localization.py --real-sim [--goals 8] [--worlds paper house ...]

1. Throughput: predict+update steps per second of `core.PoseFilter` (filterpy's EKF doing the
   algebra) beside a plain-numpy EKF with the same equations (the peer: what filterpy costs),
   and the whole `Localizer` on the synthetic 60 s loop (odometry at 50 Hz, landmarks at 10 Hz),
   in odometry messages per second. Target: >= 5 kHz predict+update, so the filter is never the
   bottleneck at 50 Hz odometry times any real-time factor a test uses.
2. Accuracy: pose error over `--seeds` seeded runs of the standard trajectory (two laps of a
   1 m square past eight landmarks, the sim's noise levels): the EKF beside odometry alone,
   plus the mean NEES (3 is consistent). This generator shares the filter's noise model, so
   these figures say the filter is right about the model, not that the model is right.
3. ``--real-sim``: the EKF against ``<ns>/sim/truth`` over the navigation benchmark's runs
   (bench/bench_navigation.py: the whole stack through the launcher, seeded goals drawn from the
   reachable free space), per world, with the motor drive (and the kinematic one beside it):
   position RMSE and max error, mean NEES over (x, y, theta), and the NEES band share: the
   share of poses whose NEES lies inside the two-sided 95 % interval of chi-square with 3
   degrees of freedom, [0.216, 9.35] (95 % for a consistent filter; far below with an
   overconfident one, and a share above the upper end says where).
4. ``--odometry-noise``: the process noise measured on the sim's own odometry, the figure the
   filter's ``wheel_noise_m2_per_m`` is tuned to. The sim core (no Zenoh) drives a nav-like
   script in an open room (2 s pieces, seeded: full speed ahead, in-place turns up to
   2.84 rad/s, arcs), and per wheel the odometry's travel (from the published v, w) is compared
   with the contact point's true travel (from the body's motion): over windows of 0.1, 1 and
   5 s, ``k_eff = E[(error over the window)^2] / E[|travel over the window|]`` (m^2 per m, the
   model's random walk). With the kinematic drive it recovers the encoder noise set in the sim
   (2e-5): the check of the method. With the motor drive slip adds to it.
5. ``--nees-band [--runs 100] [--laps 2]``: where the bound of the real-sim NEES test
   (tests/integration/test_localization_real_sim.py) comes from. The sim core (no Zenoh)
   drives the test's open-loop 1 m square in turtlebot3_world with the motor drive, `--laps`
   laps (default: the test's) per run and one run per sim seed (so every run is a new draw of
   the encoder, slip and landmark noise), and the recorded odometry and landmarks are replayed
   through the `Localizer` three times: with the default noise model, and with the odometry
   trusted 3 and 10 times too much. Per run: the mean NEES and the band share. The table gives
   their spread over the runs and how many runs each check fails: a bound that fails a
   consistent filter in a few runs per hundred makes a flaky test, one that passes the 10x
   overconfident filter a blind one.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.geometry import wrap_angle  # noqa: E402
from services.localization import models  # noqa: E402
from services.localization import scenario as S  # noqa: E402
from services.localization.config import LocalizationConfig  # noqa: E402
from services.localization.core import Localizer, PoseFilter  # noqa: E402

TARGET_HZ = 5000.0
NEES_BAND = (0.2158, 9.3484)
"""Two-sided 95 % interval of chi-square with 3 degrees of freedom (the NEES of a consistent
3-state filter, per sample)."""


def ekf_figures(truth: list, poses: list, after_s: float = 0.0) -> dict[str, float]:
    """EKF against ground truth: each PoseWithCovariance matched to the Pose2D of the same stamp
    (within 11 ms; both run at 50 Hz off the same clock). Position RMSE and max (m), heading
    RMSE (deg), mean NEES, the share inside NEES_BAND and the share above it."""
    ts = np.array([t.stamp for t in truth])
    order = np.argsort(ts)
    ts = ts[order]
    tr = np.array([[t.x, t.y, t.theta] for t in truth])[order]
    errs, nees = [], []
    for p in poses:
        if p.stamp < after_s:
            continue
        i = int(np.clip(np.searchsorted(ts, p.stamp), 0, len(ts) - 1))
        if abs(ts[i] - p.stamp) > 0.011:
            continue
        e = np.array([p.x - tr[i, 0], p.y - tr[i, 1], wrap_angle(p.theta - tr[i, 2])])
        cov = np.asarray(p.cov, dtype=float).reshape(3, 3)
        errs.append(e)
        nees.append(float(e @ np.linalg.solve(cov, e)))
    if not errs:
        return {"n": 0}
    err, nv = np.array(errs), np.array(nees)
    pos = np.hypot(err[:, 0], err[:, 1])
    return {"n": len(nv), "rmse_m": float(np.sqrt(np.mean(pos ** 2))), "max_m": float(pos.max()),
            "head_rmse_deg": math.degrees(float(np.sqrt(np.mean(err[:, 2] ** 2)))),
            "nees_mean": float(nv.mean()), "nees_median": float(np.median(nv)),
            "band": float(np.mean((nv >= NEES_BAND[0]) & (nv <= NEES_BAND[1]))),
            "above": float(np.mean(nv > NEES_BAND[1]))}


def print_ekf_table(rows: list[tuple[str, str, dict[str, float]]]) -> None:
    """rows: (world, drive, ekf_figures)."""
    print(f"{'world':<18}{'drive':<11}{'poses':>7}{'RMSE m':>9}{'max m':>8}{'head deg':>10}"
          f"{'NEES mean':>11}{'median':>8}{'in band':>9}{'above':>7}")
    for world, drive, f in rows:
        if not f.get("n"):
            print(f"{world:<18}{drive:<11}{0:>7}")
            continue
        print(f"{world:<18}{drive:<11}{f['n']:>7}{f['rmse_m']:>9.4f}{f['max_m']:>8.4f}"
              f"{f['head_rmse_deg']:>10.2f}{f['nees_mean']:>11.2f}{f['nees_median']:>8.2f}"
              f"{f['band']:>9.1%}{f['above']:>7.1%}")
    print(f"(in band: NEES inside {NEES_BAND}, the 95 % interval of chi-square(3); 95 % is "
          "consistent)")


class NumpyEKF:
    """The same EKF (models, gate, Joseph update) in plain numpy, without filterpy: the peer."""

    def __init__(self, cfg: LocalizationConfig) -> None:
        self.cfg = cfg
        self.x = np.array([cfg.initial_x_m, cfg.initial_y_m, cfg.initial_theta_rad])
        self.P = np.diag([cfg.initial_sigma_xy_m ** 2] * 2 + [cfg.initial_sigma_theta_rad ** 2])
        self.R = np.diag([cfg.range_sigma_m ** 2, cfg.bearing_sigma_rad ** 2])
        self.gate = models.gate_threshold(cfg.gate_probability)
        self.A = np.eye(3)
        self.Q = np.empty((3, 3))
        self.H = np.empty((2, 3))
        self.I = np.eye(3)

    def predict(self, v: float, w: float, dt: float) -> None:
        c = self.cfg
        g = self.x[2]
        models.motion_jacobian(g, v, dt, out=self.A)
        var_r, var_l = models.wheel_travel_variances(v, w, dt, c.robot.wheel_separation_m,
                                                     c.wheel_noise_m2_per_m,
                                                     c.wheel_noise_floor_m2_per_s)
        models.process_noise(g, var_r, var_l, c.robot.wheel_separation_m, out=self.Q)
        self.x[:] = models.motion(self.x[0], self.x[1], g, v, w, dt)
        self.P = self.A @ self.P @ self.A.T + self.Q

    def update(self, lx: float, ly: float, r: float, b: float) -> bool:
        x, y, g = self.x
        r_hat, b_hat = models.observe(x, y, g, lx, ly)
        H = models.observation_jacobian(x, y, lx, ly, out=self.H)
        S_ = H @ self.P @ H.T + self.R
        e = np.array([r - r_hat, wrap_angle(b - b_hat)])
        Si = np.linalg.inv(S_)
        if e @ Si @ e > self.gate:
            return False
        K = self.P @ H.T @ Si
        self.x = self.x + K @ e
        self.x[2] = wrap_angle(self.x[2])
        ikh = self.I - K @ H
        self.P = ikh @ self.P @ ikh.T + K @ self.R @ K.T
        return True


def _steps_per_s(filt, repeat: int, n: int = 4000) -> tuple[float, float, float]:
    """Best-of-`repeat` rates (per second) of predict alone, update alone, predict+update."""
    lx, ly = 1.5, 0.7
    rng = np.random.default_rng(0)
    v = rng.uniform(0.0, 0.22, n)
    w = rng.uniform(-1.0, 1.0, n)
    best = [0.0, 0.0, 0.0]
    for _ in range(repeat):
        t0 = time.perf_counter()
        for i in range(n):
            filt.predict(v[i], w[i], 0.02)
        t1 = time.perf_counter()
        for i in range(n):
            r, b = models.observe(*_pose(filt), lx, ly)
            filt.update(lx, ly, r, b)
        t2 = time.perf_counter()
        for i in range(n):
            filt.predict(v[i], w[i], 0.02)
            r, b = models.observe(*_pose(filt), lx, ly)
            filt.update(lx, ly, r, b)
        t3 = time.perf_counter()
        best = [max(best[0], n / (t1 - t0)), max(best[1], n / (t2 - t1)),
                max(best[2], n / (t3 - t2))]
    return best[0], best[1], best[2]


def _pose(filt) -> tuple[float, float, float]:
    if isinstance(filt, PoseFilter):
        return filt.pose
    return float(filt.x[0]), float(filt.x[1]), float(filt.x[2])


def _scenario_rate(repeat: int) -> tuple[float, int, int]:
    sc = S.simulate(seed=1)
    n_obs = sum(len(v) for v in sc.scans.values())
    best = 0.0
    for _ in range(repeat):
        loc = Localizer(LocalizationConfig())
        loc.set_landmark_map(sc.landmarks)
        t0 = time.perf_counter()
        S.run(loc, sc)
        best = max(best, len(sc.stamps_s) / (time.perf_counter() - t0))
    return best, len(sc.stamps_s), n_obs


def _accuracy(seeds: int) -> dict[str, np.ndarray]:
    cfg = LocalizationConfig()
    rows: dict[str, list[float]] = {k: [] for k in (
        "ekf_rmse_m", "ekf_max_m", "ekf_p95_m", "ekf_head_rmse_deg", "odo_rmse_m", "odo_max_m",
        "odo_head_rmse_deg", "nees", "rejected_pct")}
    for seed in range(seeds):
        sc = S.simulate(seed=seed, duration_s=60.0)
        loc = Localizer(cfg)
        loc.set_landmark_map(sc.landmarks)
        est, cov = S.run(loc, sc)
        pos, head = S.errors(est, sc.truth)
        opos, ohead = S.errors(S.dead_reckon(sc, sc.start), sc.truth)
        err = est - sc.truth
        err[:, 2] = np.vectorize(wrap_angle)(err[:, 2])
        nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err)
        o = loc.counters.observations
        rows["ekf_rmse_m"].append(math.sqrt(np.mean(pos ** 2)))
        rows["ekf_max_m"].append(pos.max())
        rows["ekf_p95_m"].append(np.percentile(pos, 95))
        rows["ekf_head_rmse_deg"].append(math.degrees(math.sqrt(np.mean(head ** 2))))
        rows["odo_rmse_m"].append(math.sqrt(np.mean(opos ** 2)))
        rows["odo_max_m"].append(opos.max())
        rows["odo_head_rmse_deg"].append(math.degrees(math.sqrt(np.mean(ohead ** 2))))
        rows["nees"].append(nees.mean())
        rows["rejected_pct"].append(100.0 * o.rejected / max(o.accepted + o.rejected, 1))
    return {k: np.array(v) for k, v in rows.items()}


def effective_wheel_noise(drive: str, seed: int, seconds: float, windows_s: list[float]
                          ) -> list[float]:
    """k_eff (m^2/m) per window for one seeded run of the nav-like script (section 4)."""
    from services.sim.config import SimConfig
    from services.sim.core import SimCore
    from services.sim.worlds import parse_world

    room = {"spawn": [0.0, 0.0, 0.0], "walls": [{"points": [[-60, -60], [60, -60], [60, 60],
                                                              [-60, 60]],
                                                   "thickness_m": 0.1, "closed": True}]}
    core = SimCore(parse_world(room, "open", Path(".")), SimConfig(drive=drive, seed=seed))
    b = core.cfg.robot.wheel_separation_m
    odom_dt = 1.0 / core.cfg.odom.rate_hz
    true_lr, odom_lr, rows = [0.0, 0.0], [0.0, 0.0], []
    while core.time_s < seconds:
        if core.steps % 10 == 0:
            piece = np.random.default_rng([seed, int(core.time_s // 2.0)])
            kind = piece.integers(3)
            v, w = ((0.22, 0.0) if kind == 0 else (0.0, piece.uniform(-2.84, 2.84))
                    if kind == 1 else (piece.uniform(0.05, 0.22), piece.uniform(-1.5, 1.5)))
            core.command(float(v), float(w))
        (x0, y0), th0 = core.body.position, core.body.angle
        core.step()
        (x1, y1), th1 = core.body.position, core.body.angle
        mid = (th0 + th1) / 2
        ds = (x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid)
        true_lr[0] += ds - (th1 - th0) * b / 2
        true_lr[1] += ds + (th1 - th0) * b / 2
        if core.is_due(core.cfg.odom.rate_hz):
            o = core.odometry()
            odom_lr[0] += (o.v_mps - o.w_radps * b / 2) * odom_dt
            odom_lr[1] += (o.v_mps + o.w_radps * b / 2) * odom_dt
            rows.append((*true_lr, *odom_lr))
    a = np.array(rows)
    out = []
    for window_s in windows_s:
        n = int(round(window_s / odom_dt))
        num = den = 0.0
        for side in (0, 1):
            err = a[:, 2 + side] - a[:, side]
            num += float(np.mean((err[n:] - err[:-n]) ** 2))
            den += float(np.mean(np.abs(a[n:, side] - a[:-n, side])))
        out.append(num / den)
    return out


def odometry_noise(seeds: int) -> None:
    windows = [0.1, 1.0, 5.0]
    print(f"Effective wheel noise k_eff (m^2/m) of the sim's odometry, nav-like script, "
          f"{seeds} seeds x 120 s")
    print(f"{'drive':<11}" + "".join(f"{f'{w:g} s window':>14}" for w in windows))
    base = None
    for drive in ("kinematic", "motor"):
        k = np.mean([effective_wheel_noise(drive, s, 120.0, windows) for s in range(seeds)],
                    axis=0)
        print(f"{drive:<11}" + "".join(f"{x:>14.3g}" for x in k))
        if base is None:
            base = k
        else:
            print(f"{'motor/kin.':<11}" + "".join(f"{x:>14.2f}" for x in k / base))
    print(f"filter: wheel_noise_m2_per_m = {LocalizationConfig().wheel_noise_m2_per_m:g}")


def square_lap(seed: int, laps: int) -> tuple[list, list, list]:
    """`laps` laps of the real-sim NEES test's square in the sim core, sim seed `seed`: (odometry
    (stamp, v, w), landmark batches (stamp, [(id, range, bearing)]), truth (stamp, x, y, theta)),
    at the rates the sim node publishes them."""
    from services.sim.config import SimConfig
    from services.sim.core import SimCore
    from services.sim.worlds import load_world
    from tests.integration.test_localization_node import SQUARE_START, _square_command
    from tests.integration.test_localization_real_sim import LAP_S

    core = SimCore(load_world("turtlebot3_world"), SimConfig(drive="motor", seed=seed),
                   SQUARE_START)
    cfg = core.cfg
    odom, scans, truth = [], [], []
    while core.time_s < laps * LAP_S + 1.5:
        t = core.time_s
        if core.steps % cfg.steps_per(cfg.clock_rate_hz) == 0:  # the test's script, per tick
            s = t - 0.5
            core.command(*(_square_command(s % LAP_S) if s < laps * LAP_S else (0.0, 0.0)),
                         stamp_s=t)
        core.step()
        t = core.time_s
        if core.is_due(cfg.landmarks.rate_hz):
            scans.append((t, core.observe_landmarks()))
        if core.is_due(cfg.odom.rate_hz):
            o = core.odometry()
            odom.append((t, o.v_mps, o.w_radps))
            truth.append((t, *core.truth()))
    return odom, scans, truth


def lap_nees(lap: tuple[list, list, list], trust: float, after_s: float = 0.5
             ) -> tuple[float, float]:
    """(mean NEES, band share) of the `Localizer` replaying `lap` with its odometry noise
    divided by `trust` (1: the default model), judged on the poses after `after_s` with the
    real-sim test's own `nees_check`."""
    from dataclasses import replace

    from services.localization.core import Observation
    from services.sim.worlds import load_world
    from tests.integration.test_localization_node import SQUARE_START
    from tests.integration.test_localization_real_sim import nees_check

    odom, scans, truth = lap
    cfg = LocalizationConfig()
    x0, y0, th0 = SQUARE_START
    loc = Localizer(replace(cfg, initial_x_m=x0, initial_y_m=y0, initial_theta_rad=th0,
                            wheel_noise_m2_per_m=cfg.wheel_noise_m2_per_m / trust,
                            wheel_noise_floor_m2_per_s=cfg.wheel_noise_floor_m2_per_s / trust))
    loc.set_landmark_map({lm.id: (lm.x, lm.y) for lm in load_world("turtlebot3_world").landmarks})
    batches = {round(t, 4): obs for t, obs in scans}
    pairs = []
    for (t, v, w), (_, x, y, th) in zip(odom, truth):
        obs = batches.get(round(t, 4))
        if obs is not None:  # published before the odometry of its step, as the sim node does
            loc.on_landmarks(t, [Observation(i, r, b) for i, r, b in obs])
        loc.on_odom(t, v, w)
        if t >= after_s:
            pairs.append((np.array(loc.pose), loc.covariance.copy(), np.array([x, y, th])))
    return nees_check(pairs)


def nees_band(runs: int, laps: int) -> None:
    from tests.integration import test_localization_real_sim as T

    trusts = (1.0, 3.0, 10.0)
    figures: dict[float, list[tuple[float, float]]] = {k: [] for k in trusts}
    t0 = time.monotonic()
    for seed in range(runs):
        lap = square_lap(seed, laps)
        for k in trusts:
            figures[k].append(lap_nees(lap, k))
        if (seed + 1) % 10 == 0:
            print(f"  {seed + 1}/{runs} runs, {time.monotonic() - t0:.0f} s", flush=True)
    pct = (0, 1, 5, 50, 95, 99, 100)
    print(f"\nNEES of a run of {laps} lap(s) of the real-sim test's square (sim core, motor "
          f"drive, seeds 0-{runs - 1}; the Localizer replaying each run)")
    print(f"{'odometry trusted':<18}{'statistic':<11}" + "".join(f"{f'p{p}':>7}" for p in pct)
          + f"{'runs failing the check':>26}")
    low, high = T.NEES_MEAN_LOW, T.NEES_MEAN_HIGH
    for k in trusts:
        a = np.array(figures[k])
        name = "as modelled" if k == 1 else f"{k:g}x too much"
        bad_mean = int(np.sum((a[:, 0] < low) | (a[:, 0] > high)))
        print(f"{name:<18}{'mean NEES':<11}" + "".join(f"{x:>7.2f}" for x in
                                                     np.percentile(a[:, 0], pct))
              + f"{f'{bad_mean}/{runs} outside [{low:g}, {high:g}]':>26}")
        bad_share = int(np.sum(a[:, 1] < 0.85))
        print(f"{'':<18}{'share':<11}" + "".join(f"{x:>7.3f}" for x in
                                                 np.percentile(a[:, 1], pct))
              + f"{f'{bad_share}/{runs} below 0.85':>26}")
    print("A consistent filter's mean NEES is 3 and its share 0.95 on average; a lap is 35 s "
          f"of strongly correlated samples, so both spread. The test drives {T.LAPS} laps and "
          f"asserts the mean NEES in [{low:g}, {high:g}] only.")


def real_sim(worlds: list[str], goals: int, rtf: float, seed: int, drives: list[str]) -> None:
    from bench.bench_navigation import run_world

    rows = []
    for world in worlds:
        for drive in drives:
            print(f"{world}, {drive} drive: {goals} goals, rtf {rtf}, seed {seed}", flush=True)
            r = run_world(world, goals, rtf, seed, drive, latency=False)
            rows.append((world, drive, r["ekf"]))
    print("\nEKF on the real sim (pose against <ns>/sim/truth over the navigation runs)")
    print_ekf_table(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--real-sim", action="store_true",
                    help="only section 3: the EKF on the real sim over navigation runs")
    ap.add_argument("--goals", type=int, default=8, help="goals per world (--real-sim)")
    ap.add_argument("--rtf", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--worlds", nargs="+", default=["paper", "turtlebot3_world", "house"])
    ap.add_argument("--drives", nargs="+", default=["motor", "kinematic"])
    ap.add_argument("--odometry-noise", action="store_true",
                    help="only section 4: the sim odometry's effective wheel noise")
    ap.add_argument("--nees-band", action="store_true",
                    help="only section 5: the real-sim NEES test's bound, over --runs runs")
    ap.add_argument("--runs", type=int, default=100, help="sim seeds (--nees-band)")
    ap.add_argument("--laps", type=int, default=None,
                    help="laps per run (--nees-band; default: the test's)")
    args = ap.parse_args()
    if args.nees_band:
        from tests.integration.test_localization_real_sim import LAPS
        nees_band(args.runs, args.laps or LAPS)
        return
    if args.odometry_noise:
        odometry_noise(min(args.seeds, 3))
        return
    if args.real_sim:
        real_sim(args.worlds, args.goals, args.rtf, args.seed, args.drives)
        return
    cfg = LocalizationConfig()

    print("Throughput (best of %d; steps per second)" % args.repeat)
    print(f"{'filter':<28}{'predict':>12}{'update':>12}{'pred+upd':>12}{'vs target':>11}")
    ours = _steps_per_s(PoseFilter(cfg), args.repeat)
    peer = _steps_per_s(NumpyEKF(cfg), args.repeat)
    for name, rates in (("PoseFilter (filterpy)", ours), ("plain numpy EKF (peer)", peer)):
        print(f"{name:<28}{rates[0]:>12,.0f}{rates[1]:>12,.0f}{rates[2]:>12,.0f}"
              f"{rates[2] / TARGET_HZ:>10.1f}x")
    print(f"{'ratio filterpy / numpy':<28}{ours[0] / peer[0]:>12.2f}{ours[1] / peer[1]:>12.2f}"
          f"{ours[2] / peer[2]:>12.2f}")
    rate, n_odom, n_obs = _scenario_rate(args.repeat)
    print(f"Localizer on the 60 s loop: {n_odom} odometry + {n_obs} landmark observations; "
          f"{rate:,.0f} odometry msgs/s = {rate / S.ODOM_HZ:,.0f}x real time at 50 Hz")
    print(f"target predict+update >= {TARGET_HZ:,.0f}/s: "
          f"{'MET' if ours[2] >= TARGET_HZ else 'NOT MET'}")

    print()
    print(f"Accuracy over {args.seeds} seeds of the standard 60 s loop (mean / worst seed)")
    acc = _accuracy(args.seeds)
    print(f"{'':<22}{'EKF':>16}{'odometry alone':>18}{'ratio odo/EKF':>15}")
    for label, ek, od, worst in (("position RMSE (m)", "ekf_rmse_m", "odo_rmse_m", max),
                                 ("position max (m)", "ekf_max_m", "odo_max_m", max),
                                 ("heading RMSE (deg)", "ekf_head_rmse_deg",
                                  "odo_head_rmse_deg", max)):
        e, o = acc[ek], acc[od]
        print(f"{label:<22}{e.mean():>8.4f} / {worst(e):<6.4f}{o.mean():>9.4f} / {worst(o):<6.4f}"
              f"{o.mean() / e.mean():>11.1f}x")
    print(f"{'position p95 (m)':<22}{acc['ekf_p95_m'].mean():>8.4f} / "
          f"{acc['ekf_p95_m'].max():<6.4f}")
    print(f"{'mean NEES (3 = ok)':<22}{acc['nees'].mean():>8.2f} / {acc['nees'].max():<6.2f}")
    print(f"{'gated out (%)':<22}{acc['rejected_pct'].mean():>8.2f} / "
          f"{acc['rejected_pct'].max():<6.2f}   (99 % gate: ~1 % of clean data)")


if __name__ == "__main__":
    main()
