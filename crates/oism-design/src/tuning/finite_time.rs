//! The finite-time observer's windows and the designed convergence time **t_c**
//! (docs/method.md §3.2, docs/observer.md): [`choose_window`] picks the last window (ending at
//! t_c) by its predicted error `√(σ² + σ_f²)·‖N‖_F` against the target `1e-3 μ`, the chain of
//! shorter windows before it, and each window's error bound and run-time residual check
//! ([`WindowChoice`]).
use super::report::WindowReport;
use super::solvers::{norm2, norm2_upper};
use super::spec::ControllerSpec;
use crate::model::MultiPlant;
use nalgebra::DMatrix;
use oism_core::finite_time::WindowGains;
use oism_core::{Error, Profile, Result};

/// The chosen windows of the finite-time observer.
#[derive(Clone, Debug)]
pub struct WindowChoice {
    /// t_c = K_w dt.
    pub t_c: f64,
    /// K_w.
    pub window: usize,
    /// Δ.
    pub spacing: usize,
    /// S.
    pub points: usize,
    /// ‖N‖_F.
    pub noise_gain: f64,
    /// σ_min/σ_max of Ψ.
    pub conditioning: f64,
    /// Predicted error at t_c.
    pub predicted: f64,
    /// Target error.
    pub target: f64,
    /// predicted ≤ target.
    pub meets: bool,
    /// How it was chosen.
    pub rule: String,
    /// Every window (the earlier, shorter ones improve on the prior before t_c), shortest first.
    pub all: Vec<WindowReport>,
    /// Taylor order of the exact update.
    pub taylor: usize,
}

/// The factor on a window's predicted (RMS) error in the bound that β covers after it.
pub const ESTIMATE_MARGIN: f64 = 10.0;

/// `max_{0 ≤ τ ≤ t} ‖e^{Â τ}‖₂` on 50 steps of h = t/50 (to be multiplied by `e^{‖Â‖ h}`, the
/// bound between them, by [`window_peak`]), or infinity.
fn window_peak_samples(ahat: &DMatrix<f64>, t: f64) -> f64 {
    let h = t / 50.0;
    let scale = crate::linalg::safe_norm(ahat) * h;
    if !(scale.is_finite() && scale < 700.0) {
        return f64::INFINITY;
    }
    let step = (ahat * h).exp();
    let mut e = DMatrix::<f64>::identity(ahat.nrows(), ahat.nrows());
    let mut peak = 1.0f64;
    let n = ahat.nrows();
    for _ in 0..50 {
        e = &e * &step;
        // From n̄ ≥ 64 on the O(n̄²) bound √(‖E‖₁ ‖E‖_∞) ≥ ‖E‖₂ (as in `envelope`).
        peak = peak.max(if n >= 64 { norm2_upper(&e) } else { norm2(&e) });
    }
    peak
}

/// `max_{0 ≤ τ ≤ t} ‖e^{Â τ}‖₂` from [`window_peak_samples`]' `samples`.
fn window_peak(ahat: &DMatrix<f64>, ahat_norm: Option<f64>, t: f64, samples: f64) -> f64 {
    if samples == f64::INFINITY {
        return samples;
    }
    samples * (ahat_norm.unwrap_or_else(|| norm2(ahat)) * (t / 50.0)).exp()
}

/// The last window is used only if its predicted error is at most this part of r0; an earlier
/// one if at most ten times that and half the prior's bound b(t).
pub const USEFUL_FRACTION: f64 = 1.0;

/// The part of r0 that a window's error bound always allows (see [`choose_window`]).
pub const CHECK_FLOOR: f64 = 1e-3;

/// Windows shorter than this (samples) get no run-time check.
pub const MIN_CHECKED_WINDOW: usize = 10;

/// Largest number of stored window gains (Σ S·n̄·p̄ numbers, 8 MB).
pub const WINDOW_STORAGE_MAX: usize = 1 << 20;

/// Relative floor of the window's model error at dt = 1e-4: `σ_f = r0 ‖C‖ · max(MODEL_FLOOR ·
/// (dt/1e-4)², 1e-14)`. What remains is the curvature of s within a sample (its linear part
/// is modelled), which accumulates as dt²; measured on the output-feedback suite (the error
/// of each window's estimate over its noise gain reached 4e-11 at r0‖C‖ ≈ 6, docs/observer.md).
pub const MODEL_FLOOR: f64 = 3e-12;

/// The windows of the finite-time observer.
///
/// The last window ends at t_c: the given `spec.t_c`, or the first of `{0.005, 0.01, 0.02,
/// 0.05}·T` whose predicted error `√(σ² + σ_f²)·‖N‖_F` (σ: `spec.noise`, σ_f: [`MODEL_FLOOR`])
/// is at most the target `1e-3 μ`, else the candidate with the smallest predicted error
/// (flagged as missing the target). Before it, windows of K/2, K/4, … samples (while they have
/// enough points) whose predicted error is below half the prior's bound b(t) replace the prior
/// early: the transient before t_c is what the cost pays for. At most 101 points a window and
/// [`WINDOW_STORAGE_MAX`] stored numbers in all.
pub fn choose_window(
    sys: &MultiPlant,
    l_gain: &DMatrix<f64>,
    spec: &ControllerSpec,
    horizon: f64,
    b: &Profile,
    r0: f64,
    l: usize,
    overridden: &mut Vec<String>,
) -> Result<WindowChoice> {
    let job = || Ok(());
    let view = |_: &()| (b.clone(), None);
    choose_window_with(sys, l_gain, spec, horizon, job, view, r0, l, overridden)
        .map(|(_, (w, _))| w)
}

/// [`choose_window`] with the bound b(t) (and ‖Ã − L C‖₂ where the caller has it: one SVD of
/// n̄×n̄ less) from `job`, which runs alongside the last window's least squares (it needs
/// neither: the tuning's envelope), with the gains of the chosen windows (for the
/// controller, which would compute them again).
pub(super) fn choose_window_with<T: Send>(
    sys: &MultiPlant,
    l_gain: &DMatrix<f64>,
    spec: &ControllerSpec,
    horizon: f64,
    job: impl FnOnce() -> Result<T> + Send,
    view: impl Fn(&T) -> (Profile, Option<f64>),
    r0: f64,
    l: usize,
    overridden: &mut Vec<String>,
) -> Result<(T, (WindowChoice, Vec<WindowGains>))> {
    use oism_core::finite_time::{ErrorModel, Window};
    let model = ErrorModel::new(sys.stacked(), l_gain, spec.dt)?;
    let (n, p) = (sys.n(), sys.p());
    let dt = spec.dt;
    // ‖C‖₂ once (an SVD): the floor's and the residual checks'.
    let c_norm = norm2(&sys.c);
    let floor = r0 * c_norm * (MODEL_FLOOR * (dt / 1e-4).powi(2)).max(1e-14);
    let sigma = (spec.noise * spec.noise + floor * floor).sqrt();
    let target = 1e-3 * spec.mu.max(f64::MIN_POSITIVE);
    let max_points = (WINDOW_STORAGE_MAX / (n * p).max(1)).clamp(2, 101);
    // Enough points for the outputs to determine the state, with room to average.
    let min_points = ((2 * n).div_ceil(p) + 1).min(max_points);
    // Truncation of the early windows: a direction of r is estimated only if noise (σ_eff per
    // output sample) moves it by less than r0 (dropping it leaves up to r0 there).
    // The early windows are replaced within one window and projected onto b(t), so they may
    // trust the model more: a tenth of the floor.
    let sigma_early = (spec.noise * spec.noise + 0.01 * floor * floor).sqrt();
    let early_floor = sigma_early / r0.max(f64::MIN_POSITIVE);
    // Δ first (the fewest samples between points that keeps S ≤ max_points), then K rounded up
    // to a multiple of it: windows of any length, not only multiples of 100.
    let shape = |k: usize| -> (usize, usize, usize) {
        let spacing = if k == 0 {
            1
        } else {
            k.div_ceil(max_points - 1).max(1)
        };
        let window = spacing * k.div_ceil(spacing);
        (window, spacing, window / spacing + 1)
    };
    let build_with = |k: usize, floor: f64| -> Result<(WindowReport, WindowGains)> {
        crate::interrupt::poll_now()?;
        let (window, spacing, points) = shape(k);
        let g = model.window(Window {
            window,
            spacing,
            floor,
            residual_tol: f64::INFINITY,
            error_bound: f64::INFINITY,
        })?;
        let report = WindowReport {
            t: window as f64 * dt,
            window,
            spacing,
            points,
            noise_gain: g.noise_gain,
            conditioning: g.conditioning,
            predicted_error: sigma * g.noise_gain,
            floor,
            rank: g.rank,
            residual_tol: f64::INFINITY,
            error_bound: f64::INFINITY,
        };
        Ok((report, g))
    };
    let build = |k: usize| -> Result<(WindowReport, WindowGains)> {
        let (w, g) = build_with(k.max(min_points - 1), 0.0)?;
        if w.rank < n {
            return Err(Error::value(
                "t_c",
                format!(
                    "a window of {} samples does not determine the state",
                    w.window
                ),
            ));
        }
        Ok((w, g))
    };
    let steps = |t: f64| ((t / dt).round() as usize).max(1);
    let given = &mut *overridden;
    let select = || -> Result<((WindowReport, WindowGains), String)> {
        Ok(if let Some(t) = spec.t_c {
            if !(t.is_finite() && t > 0.0 && t < horizon) {
                return Err(Error::value(
                    "t_c",
                    format!("{t} must be finite, > 0 and below the horizon {horizon}"),
                ));
            }
            given.push("t_c".into());
            (build(steps(t))?, format!("given ({t} s)"))
        } else {
            let mut best: Option<(WindowReport, WindowGains)> = None;
            let mut last_err = None;
            let mut chosen = None;
            for frac in [0.005, 0.01, 0.02, 0.05] {
                let k = steps(frac * horizon);
                if (k as f64) * dt >= horizon {
                    continue;
                }
                match build(k) {
                    Ok((w, g)) if w.predicted_error <= target => {
                        let rule = format!(
                            "the shortest of {{0.005, 0.01, 0.02, 0.05}}·T whose predicted error {:.2e} <= 1e-3·μ (σ = {:.1e}, l = {l})",
                            w.predicted_error, spec.noise
                        );
                        chosen = Some(((w, g), rule));
                        break;
                    }
                    Ok((w, g)) => {
                        if best
                            .as_ref()
                            .is_none_or(|(b, _)| w.predicted_error < b.predicted_error)
                        {
                            best = Some((w, g));
                        }
                    }
                    Err(e) => last_err = Some(e),
                }
            }
            match (chosen, best) {
                (Some(c), _) => c,
                (None, Some((w, g))) => {
                    let rule = format!(
                        "none of {{0.005, 0.01, 0.02, 0.05}}·T meets 1e-3·μ = {:.2e} (σ = {:.1e}, l = {l}); the least predicted error {:.2e} was taken",
                        target, spec.noise, w.predicted_error
                    );
                    ((w, g), rule)
                }
                (None, None) => {
                    return Err(last_err.unwrap_or_else(|| {
                        Error::value(
                            "t_c",
                            format!("the horizon {horizon} is too short for a window of {min_points} points at dt = {dt}"),
                        )
                    }))
                }
            }
        })
    };
    // Earlier windows: 0.7 K, 0.49 K, …, 1 and y(0) alone (truncated where they cannot resolve a
    // direction), kept when their predicted error is a small part of the prior's r0.
    let earlier = |last: &WindowReport| {
        let mut ks = vec![];
        let mut k = last.window * 7 / 10;
        loop {
            ks.push(k);
            // y(0) alone (k = 0) only without designed noise: with noise x̂(0) stays the prior
            // x̃(0), never worse whatever the noise draws.
            if k == 0 || (k == 1 && spec.noise > 0.0) {
                break;
            }
            k = if k <= 2 { k - 1 } else { k * 7 / 10 };
        }
        ks
    };
    let ahat = &sys.a_tilde - l_gain * &sys.c;
    // After the last window, in its task: every earlier window the storage cap allows and the
    // samples of the peak of e^{Â τ} over the last window. None of it needs b(t), so all of it
    // runs beside the envelope; which windows are kept is decided below, in order, as one at a
    // time.
    type Built = Option<Result<(WindowReport, WindowGains)>>;
    type Selected = (((WindowReport, WindowGains), String), Vec<Built>, f64);
    let select_all = |wk: &crate::interrupt::Worker| -> Result<Selected> {
        let mut select = select;
        let ((last, last_gains), rule) = select()?;
        let stored = last.points * n * p;
        // The windows are independent: built in parallel (each an SVD least squares), every
        // one the loop below could keep.
        let built: Vec<Built> = {
            use rayon::prelude::*;
            earlier(&last)
                .par_iter()
                .map(|&k| {
                    let (window, _, points) = shape(k);
                    (window < last.window && stored + points * n * p <= WINDOW_STORAGE_MAX)
                        .then(|| wk.run(|| build_with(k, early_floor)))
                })
                .collect()
        };
        let samples = window_peak_samples(&ahat, last.t);
        Ok((((last, last_gains), rule), built, samples))
    };
    // Both at once, each task polling for an interrupt; the envelope's error first (its order
    // when one ran after the other).
    let (bounds, selected) = crate::interrupt::parallel(|wk| {
        Ok(rayon::join(|| wk.run(job), || wk.run(|| select_all(wk))))
    })?;
    let bounds = bounds?;
    let (((last, last_gains), rule), built, samples) = selected?;
    let (b, ahat_norm) = view(&bounds);
    let b = &b;
    if last.t >= horizon {
        return Err(Error::value(
            "t_c",
            format!(
                "the window ({} s) does not fit in the horizon {horizon}",
                last.t
            ),
        ));
    }
    let mut all = vec![last.clone()];
    let mut gains = vec![last_gains];
    let mut stored = last.points * n * p;
    let useful = |w: &WindowReport| {
        w.predicted_error <= (0.5 * b.eval(w.t)).min(10.0 * USEFUL_FRACTION * r0)
    };
    for (&k, w) in earlier(&last).iter().zip(built) {
        // The storage cap is checked before the (SVD) work of a window.
        let (window, _, points) = shape(k);
        if window < all[0].window && stored + points * n * p <= WINDOW_STORAGE_MAX {
            if let Some(Ok((w, g))) = w {
                if useful(&w) {
                    stored += w.points * n * p;
                    all.insert(0, w);
                    gains.insert(0, g);
                }
            }
        }
    }
    // The run-time check of each full-rank window: its error is designed below
    // ESTIMATE_MARGIN·e_i·G (what β covers), so the output residual stays below ‖C‖ times that
    // plus the noise (6σ per output).
    let peak = window_peak(&ahat, ahat_norm, last.t, samples);
    for w in &mut all {
        // A truncated window leaves the unresolved part of r(0) (≤ r0) in its error. The
        // floor CHECK_FLOOR·r0 keeps the run-time checks to gross contradictions (model error):
        // the model's own residual in the first samples is not white, and reached 100× a short
        // window's predicted error on §6.
        w.error_bound = peak
            * (ESTIMATE_MARGIN * w.predicted_error
                + CHECK_FLOOR * r0
                + if w.rank < n { r0 } else { 0.0 });
        // Windows of a few samples see the largest intra-sample motion of s (the error is
        // largest at the start), which the floor does not cover (measured: up to 4× their
        // predicted error, which ε_s in β absorbs): no run-time check for them.
        if w.rank == n && w.window >= MIN_CHECKED_WINDOW {
            w.residual_tol = c_norm * w.error_bound + 6.0 * sigma * (p as f64).sqrt();
        }
    }
    let last = all.last().cloned().unwrap_or(last);
    // A window whose predicted error is not a small part of r0 (noise beyond what the windows
    // can average) would only replace the prior by noise: then no window at all, and x̂ is the
    // exactly advanced Luenberger x̃.
    let (all, rule) = if last.predicted_error > USEFUL_FRACTION * r0 {
        gains.clear();
        (
            vec![],
            format!(
                "no window: the least predicted error {:.2e} exceeds {USEFUL_FRACTION}·r0 = {:.2e} (σ = {:.1e}, l = {l}), so x̂ is the Luenberger prior x̃ alone",
                last.predicted_error,
                USEFUL_FRACTION * r0,
                spec.noise
            ),
        )
    } else {
        (all, rule)
    };
    let none = all.is_empty();
    Ok((
        bounds,
        (
            WindowChoice {
                t_c: if none { 0.0 } else { last.t },
                window: if none { 0 } else { last.window },
                spacing: if none { 0 } else { last.spacing },
                points: if none { 0 } else { last.points },
                noise_gain: last.noise_gain,
                conditioning: last.conditioning,
                predicted: last.predicted_error,
                target,
                meets: !none && last.predicted_error <= target,
                rule,
                all,
                taylor: model.taylor_order(),
            },
            gains,
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::super::{plant_blocks, tune_with_windows, Bound, ControllerSpec};
    use nalgebra::DMatrix;
    use oism_core::finite_time::ErrorModel;
    use oism_core::StackedPlant;

    /// The windows' gains the tuning hands to the controller are the ones it will look for:
    /// one per reported window, made by the controller's own error model (so
    /// `Controller::with_window_gains` computes none of them again).
    #[test]
    fn the_tunings_window_gains_match_the_controllers_model() {
        let (sys, _) = crate::testing::random_system(3, 4, 4, 2, 1, None, -0.5);
        let spec = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4);
        let (g, wg) = tune_with_windows(&sys, &spec, 2.0).unwrap();
        assert!(!g.windows.is_empty());
        assert_eq!(wg.len(), g.windows.len());
        let plant = StackedPlant::new(plant_blocks(&sys)).unwrap();
        let l = DMatrix::from_row_iterator(sys.n(), sys.p(), g.l_gain.iter().flatten().copied());
        let key = ErrorModel::new(&plant, &l, spec.dt).unwrap().key();
        for (w, r) in wg.iter().zip(&g.windows) {
            assert_eq!(w.model_key(), key);
            assert_eq!((w.spec.window, w.spec.spacing), (r.window, r.spacing));
            assert_eq!(w.spec.floor.to_bits(), r.floor.to_bits());
        }
    }

    /// The controller the tuning builds on the design's stacked plant is the one built from
    /// the blocks alone (`Controller::with_window_gains`); another plant is refused.
    #[test]
    fn the_controller_on_the_designs_plant_is_the_one_from_the_blocks() {
        let (sys, _) = crate::testing::random_system(3, 4, 4, 2, 1, None, -0.5);
        let spec = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4);
        let n = sys.n();
        let schedule = oism_core::Table::new(0.0, 1.0, n + 1, vec![0.0; n + 1]).unwrap();
        let d = oism_core::Table::new(0.0, 1.0, n, vec![0.0; n]).unwrap();
        let (ctrl, _) = spec.build(&sys, schedule, d, 2.0).unwrap();
        let config = ctrl.config().clone();
        let fresh = oism_core::Controller::with_window_gains(config.clone(), vec![]).unwrap();
        assert_eq!(format!("{ctrl:?}"), format!("{fresh:?}"));
        let (other, _) = crate::testing::random_system(4, 4, 4, 2, 1, None, -0.5);
        assert!(
            oism_core::Controller::with_plant(config, other.stacked().clone(), vec![]).is_err()
        );
    }
}
