//! From a controller to firmware source (docs/embedded.md): its tables as `static` data.
//!
//! - [`export`]: a [`Controller`] (with what its file knows of the design, [`DesignNotes`]) →
//!   an [`Export`]: the tables of `oism_core::embedded` at f64 or f32 ([`Precision`]), their
//!   sizes in bytes, and the source texts.
//! - [`Export::write_rust`]: one Rust file of `static` arrays and
//!   `pub static CONTROLLER: oism_core::embedded::Tables<'static, T>`, to `include!`.
//! - [`Export::write_c`]: a C folder: `oism_controller.h` / `oism_controller.c` (`static const`
//!   arrays and the `OismTables` that the oism-ffi C ABI takes, `crates/oism-ffi/include/oism.h`)
//!   and `oism_plant.c`, the plants sampled exactly at dt for a simulation on the host
//!   (`examples/c/run.c`; not needed on the target).
//!
//! Every file starts with a comment stating the design (λ*, V*, dt, T, q, μ; "not recorded"
//! where the controller's file does not know one) and the bytes of each table and in total.
//! Numbers are printed so that they read back to the same bits ([`literal`]).
//!
//! **Flash budget** ([`ExportOptions::max_bytes`]): when the tables exceed it, the time tables
//! (the gain schedule, d(t) and every tabulated gain profile — the only ones whose size is a
//! choice) are resampled on coarser uniform grids over the same time span, see [`coarsen`];
//! the plant and observer matrices are fixed. The cost of coarsening is measured by two
//! simulated runs (oism's simulator, f64) from the design's x(0) with γ = 0 over the horizon,
//! full tables against coarse ones: the worst plant cost and max |x − x̂| after t_c
//! ([`Accuracy`]).
use crate::simulate::{simulate_with, CostWeights, Gamma, SimOptions};
use oism_core::embedded::OwnedTables;
use oism_core::{Controller, Error, Result};
use std::fmt::Write as _;
use std::path::Path;

pub mod coarsen;
mod emit_c;
mod emit_rust;
pub mod literal;

pub use literal::Precision;

/// Bytes of a `usize` / `size_t` entry as counted in the sizes: 4, a 32-bit target (Cortex-M).
/// On a 64-bit host the offsets take twice that (a few dozen bytes).
pub const USIZE_BYTES: usize = 4;

/// What is known of the design a controller comes from (all optional: a file may not record
/// them).
#[derive(Clone, Debug, Default)]
pub struct DesignNotes {
    /// λ*, the min-max weights.
    pub lambda: Option<Vec<f64>>,
    /// LQ weights and designed costs (V* = `designed_value`).
    pub costs: Option<CostWeights>,
    /// The design's nominal x(0) (n̄).
    pub x0: Option<Vec<f64>>,
    /// The observer's initial estimate x̃(0) (None = zero).
    pub x_tilde0: Option<Vec<f64>>,
    /// The bound q on |γ| the gains were tuned for.
    pub q: Option<f64>,
    /// The bound μ on |x_a(0)| the gains were tuned for.
    pub mu: Option<f64>,
}

impl DesignNotes {
    /// From a controller document (`oism-controller` JSON as `Controller.save` writes it):
    /// the controller (rebuilt, so validated) and what the document records (`mu` and
    /// `x_tilde0` are the Python bindings' extra keys; λ* is not in the format).
    pub fn from_json(text: &str) -> Result<(Controller, DesignNotes)> {
        let saved = crate::SavedController::from_json(text)?;
        let ctrl = saved.build()?;
        let v: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| Error::value("json", format!("not an oism controller: {e}")))?;
        let n = ctrl.n();
        let vec_of = |key: &str| -> Result<Option<Vec<f64>>> {
            match v.get(key) {
                None | Some(serde_json::Value::Null) => Ok(None),
                Some(x) => {
                    let xs: Option<Vec<f64>> = x
                        .as_array()
                        .and_then(|a| a.iter().map(serde_json::Value::as_f64).collect());
                    match xs {
                        Some(xs) if xs.len() == n => Ok(Some(xs)),
                        _ => Err(Error::value(key, format!("must be a list of {n} numbers"))),
                    }
                }
            }
        };
        let x_tilde0 = vec_of("x_tilde0")?;
        let x0 = vec_of("x0")?;
        Ok((
            ctrl,
            DesignNotes {
                lambda: None,
                costs: saved.costs,
                x0,
                x_tilde0,
                q: saved.q_bound,
                mu: v.get("mu").and_then(serde_json::Value::as_f64),
            },
        ))
    }
}

/// Options of [`export`].
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// The scalar of the tables (default f64).
    pub precision: Precision,
    /// A flash budget in bytes for the tables ([`Export::total_bytes`]); None: no limit.
    pub max_bytes: Option<usize>,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            precision: Precision::F64,
            max_bytes: None,
        }
    }
}

/// One table (one static array) of an export.
#[derive(Clone, Debug, PartialEq)]
pub struct TableSize {
    /// Its path in `Tables` (`schedule.values`, `observer.window_blocks`, …).
    pub name: String,
    /// Entries.
    pub len: usize,
    /// Bytes (entries × the scalar's size; [`USIZE_BYTES`] for offsets).
    pub bytes: usize,
    /// A time table that the budget option may coarsen.
    pub coarsenable: bool,
}

/// What coarsening costs, on the design's x(0) with γ = 0 over the horizon (f64 runs).
#[derive(Clone, Debug, PartialEq)]
pub struct Accuracy {
    /// Worst plant cost max_a J_a with the full tables (None: the file has no LQ weights).
    pub full_worst_cost: Option<f64>,
    /// The same with the coarse tables.
    pub coarse_worst_cost: Option<f64>,
    /// max |x − x̂| after t_c with the full tables.
    pub full_error: f64,
    /// The same with the coarse tables.
    pub coarse_error: f64,
    /// max over the run of |u_coarse − u_full|.
    pub max_du: f64,
    /// t_c (s).
    pub t_c: f64,
    /// Whether a run diverged (then the figures cover the samples before it).
    pub diverged: bool,
}

/// What single precision costs, measured by two runs of the embedded loop
/// ([`crate::simulate::simulate_embedded`]) from the design's x(0) with γ = 0 over the horizon:
/// the exported f32 tables against the same controller's f64 tables.
#[derive(Clone, Debug, PartialEq)]
pub struct PrecisionCheck {
    /// max |x − x̂| after t_c, f32 and f64.
    pub error_f32: f64,
    /// See [`PrecisionCheck::error_f32`].
    pub error_f64: f64,
    /// Worst plant cost, f32 and f64 (None: no LQ weights, or the run diverged).
    pub worst_cost_f32: Option<f64>,
    /// See [`PrecisionCheck::worst_cost_f32`].
    pub worst_cost_f64: Option<f64>,
    /// When the f32 estimator fell back to its prior x̃ (s), if it did.
    pub fallback_f32: Option<f64>,
    /// The same in f64.
    pub fallback_f64: Option<f64>,
    /// Whether the f32 run diverged.
    pub diverged_f32: bool,
}

/// The relative change of the worst cost from f64 to f32 above which an f32 export warns.
pub const F32_COST_TOLERANCE: f64 = 1e-2;

/// How the tables were coarsened to fit a budget.
#[derive(Clone, Debug, PartialEq)]
pub struct Coarsening {
    /// The budget (bytes).
    pub max_bytes: usize,
    /// Total bytes before.
    pub full_bytes: usize,
    /// `(table, rows before, rows after)` of each resampled table.
    pub rows: Vec<(String, usize, usize)>,
    /// What it costs (None: the file records no x(0) to run from).
    pub accuracy: Option<Accuracy>,
}

/// An exported controller: its tables' sizes and the source texts.
#[derive(Clone, Debug)]
pub struct Export {
    /// The scalar.
    pub precision: Precision,
    /// Every table, in `Tables` order.
    pub sizes: Vec<TableSize>,
    /// Σ bytes of the tables.
    pub total_bytes: usize,
    /// Scalars of caller storage for the state (`Tables::state_len`).
    pub state_len: usize,
    /// The coarsening done to fit the budget (None: none was needed or asked).
    pub coarsening: Option<Coarsening>,
    /// f32 tables against f64 on the design's x(0) (None: f64 export, or no x(0) recorded).
    pub precision_check: Option<PrecisionCheck>,
    /// What the export could not promise (an f32 loop that falls back or diverges, …): one
    /// sentence each. The CLI prints them and exits 1; `Controller.export` warns.
    pub warnings: Vec<String>,
    /// The header comment of every file (without comment markers), one line each.
    pub header: Vec<String>,
    /// The Rust file.
    pub rust: String,
    /// `oism_controller.h`.
    pub c_header: String,
    /// `oism_controller.c`.
    pub c_source: String,
    /// `oism_plant.c` (the plants sampled at dt, for host simulation).
    pub c_plant: String,
}

impl Export {
    /// Writes the Rust file (atomically; failures are errors named `path`).
    pub fn write_rust(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::io::write_text(path, &self.rust)
    }

    /// Writes the C folder (created if missing): `oism_controller.h`, `oism_controller.c`,
    /// `oism_plant.c`.
    pub fn write_c(&self, dir: impl AsRef<Path>) -> Result<()> {
        let dir = dir.as_ref();
        if dir.exists() && !dir.is_dir() {
            return Err(Error::value(
                "path",
                format!("cannot write {}: not a directory", dir.display()),
            ));
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| Error::value("path", format!("cannot write {}: {e}", dir.display())))?;
        crate::io::write_text(dir.join(C_HEADER), &self.c_header)?;
        crate::io::write_text(dir.join(C_SOURCE), &self.c_source)?;
        crate::io::write_text(dir.join(C_PLANT), &self.c_plant)
    }

    /// What the exporter prints: the header lines.
    pub fn report(&self) -> String {
        let mut s = String::new();
        for l in &self.header {
            let _ = writeln!(s, "{l}");
        }
        s
    }
}

/// The C file names.
pub const C_HEADER: &str = "oism_controller.h";
/// See [`C_HEADER`].
pub const C_SOURCE: &str = "oism_controller.c";
/// See [`C_HEADER`].
pub const C_PLANT: &str = "oism_plant.c";

/// The controller's tables at a precision (the core's conversion: a controller the embedded
/// loop does not run is refused with its named error).
fn owned(ctrl: &Controller, prec: Precision) -> Result<Owned> {
    Ok(match prec {
        Precision::F64 => Owned::F64(ctrl.embedded::<f64>()?),
        Precision::F32 => Owned::F32(ctrl.embedded::<f32>()?),
    })
}

enum Owned {
    F64(OwnedTables<f64>),
    F32(OwnedTables<f32>),
}

/// The tables as f64 (an f32 table widened exactly), to print and measure one way.
fn widened(o: &Owned) -> Tables64 {
    match o {
        Owned::F64(t) => Tables64::of(&t.tables()),
        Owned::F32(t) => Tables64::of(&t.tables()),
    }
}

pub(crate) use emit_rust::Tables64;

/// Exports a controller (see the module documentation).
pub fn export(ctrl: &Controller, notes: &DesignNotes, opts: &ExportOptions) -> Result<Export> {
    if let Some(x0) = &notes.x0 {
        if x0.len() != ctrl.n() {
            return Err(Error::shape(
                "x0",
                format!("({},)", ctrl.n()),
                format!("({},)", x0.len()),
            ));
        }
    }
    let prec = opts.precision;
    let full = widened(&owned(ctrl, prec)?);
    let full_sizes = full.sizes(prec);
    let full_bytes: usize = full_sizes.iter().map(|s| s.bytes).sum();
    let (used, tables, coarsening) = match opts.max_bytes {
        Some(budget) if full_bytes > budget => {
            let (coarse_ctrl, rows) = coarsen::to_budget(ctrl, &full_sizes, budget, prec)?;
            let tables = widened(&owned(&coarse_ctrl, prec)?);
            let accuracy = match &notes.x0 {
                Some(x0) => Some(accuracy(ctrl, &coarse_ctrl, x0, notes)?),
                None => None,
            };
            let c = Coarsening {
                max_bytes: budget,
                full_bytes,
                rows,
                accuracy,
            };
            (coarse_ctrl, tables, Some(c))
        }
        _ => (ctrl.clone(), full, None),
    };
    let sizes = tables.sizes(prec);
    let total_bytes: usize = sizes.iter().map(|s| s.bytes).sum();
    if let Some(b) = opts.max_bytes {
        if total_bytes > b {
            return Err(Error::value(
                "max_bytes",
                format!("the coarsened tables take {total_bytes} bytes, over the budget of {b}"),
            ));
        }
    }
    let state_len = tables.state_len;
    let header = header_lines(
        &used,
        notes,
        prec,
        &sizes,
        total_bytes,
        state_len,
        &coarsening,
    );
    let (precision_check, warnings) = match (&notes.x0, prec) {
        (Some(x0), Precision::F32) => {
            let c = precision_check(&used, x0, notes)?;
            let w = precision_warnings(&c);
            (Some(c), w)
        }
        _ => (None, vec![]),
    };
    let mut header = header;
    if let Some(c) = &precision_check {
        header.push(format!(
            "f32 against f64 (embedded loop from x(0), gamma = 0, over T): max|x - x_hat| after t_c {:.3e} (f64 {:.3e}); worst plant cost {} (f64 {}); estimator fall-back {} (f64 {})",
            c.error_f32,
            c.error_f64,
            opt(c.worst_cost_f32),
            opt(c.worst_cost_f64),
            c.fallback_f32.map_or("none".into(), |t| format!("at t = {t} s")),
            c.fallback_f64.map_or("none".into(), |t| format!("at t = {t} s")),
        ));
    }
    for w in &warnings {
        header.push(format!("WARNING: {w}"));
    }
    let rust = emit_rust::file(&tables, prec, &header, notes, ctrl.n());
    let (c_header, c_source) = emit_c::controller(&tables, prec, &header, notes, &used);
    let c_plant = emit_c::plant(&used, &header, notes.x0.as_deref())?;
    Ok(Export {
        precision: prec,
        sizes,
        total_bytes,
        state_len,
        coarsening,
        precision_check,
        warnings,
        header,
        rust,
        c_header,
        c_source,
        c_plant,
    })
}

/// The f32 and f64 embedded loops of `ctrl` from x(0) with γ = 0 over the horizon.
fn precision_check(ctrl: &Controller, x0: &[f64], notes: &DesignNotes) -> Result<PrecisionCheck> {
    use crate::simulate::simulate_embedded;
    let horizon = ctrl.config().horizon;
    let costs = notes.costs.as_ref();
    let t32 = ctrl.embedded::<f32>()?;
    let t64 = ctrl.embedded::<f64>()?;
    let a = simulate_embedded(
        ctrl,
        &t32.tables(),
        x0,
        &Gamma::Zero,
        horizon,
        costs,
        false,
        |_, _, _| {},
    )?;
    let b = simulate_embedded(
        ctrl,
        &t64.tables(),
        x0,
        &Gamma::Zero,
        horizon,
        costs,
        false,
        |_, _, _| {},
    )?;
    Ok(PrecisionCheck {
        error_f32: a.converged_error,
        error_f64: b.converged_error,
        worst_cost_f32: a.worst_cost,
        worst_cost_f64: b.worst_cost,
        fallback_f32: a.fallback_time,
        fallback_f64: b.fallback_time,
        diverged_f32: a.diverged.is_some(),
    })
}

/// The sentences an f32 export must say (see [`Export::warnings`]).
fn precision_warnings(c: &PrecisionCheck) -> Vec<String> {
    let mut w = vec![];
    if c.diverged_f32 {
        w.push("the f32 loop diverges on the design's x(0): do not deploy these f32 tables".into());
    }
    if let (Some(t), None) = (c.fallback_f32, c.fallback_f64) {
        w.push(format!(
            "in f32 the finite-time estimator falls back to its prior at t = {t} s (f64: never): its windows' checks are tighter than f32 rounding; design the controller for output noise >= 1e-6 (the tuning's noise option) before an f32 export (docs/embedded.md)"
        ));
    }
    if let (Some(a), Some(b)) = (c.worst_cost_f32, c.worst_cost_f64) {
        let rel = (a - b).abs() / b.abs().max(f64::MIN_POSITIVE);
        // NaN (a non-finite cost) warns too.
        if rel.is_nan() || rel > F32_COST_TOLERANCE {
            w.push(format!(
                "in f32 the worst plant cost is {a:.6e}, {rel:.2e} relative from f64's {b:.6e} (over {F32_COST_TOLERANCE})"
            ));
        }
    }
    w
}

/// Two runs from x(0) with γ = 0 over the horizon, full and coarse.
fn accuracy(
    full: &Controller,
    coarse: &Controller,
    x0: &[f64],
    notes: &DesignNotes,
) -> Result<Accuracy> {
    let opts = SimOptions {
        costs: notes.costs.clone(),
        x_tilde0: notes.x_tilde0.clone(),
        ..Default::default()
    };
    let a = simulate_with(full, x0, &Gamma::Zero, &opts)?;
    let b = simulate_with(coarse, x0, &Gamma::Zero, &opts)?;
    let rows = a.u.rows().min(b.u.rows());
    let mut max_du = 0.0f64;
    for i in 0..rows {
        let d = oism_core::num::norm(
            &a.u.row(i)
                .iter()
                .zip(b.u.row(i))
                .map(|(x, y)| x - y)
                .collect::<Vec<_>>(),
        );
        max_du = if d.is_nan() { d } else { max_du.max(d) };
    }
    Ok(Accuracy {
        full_worst_cost: a.summary.worst_cost,
        coarse_worst_cost: b.summary.worst_cost,
        full_error: a.summary.converged_error,
        coarse_error: b.summary.converged_error,
        max_du,
        t_c: a.summary.t_c,
        diverged: a.diverged.is_some() || b.diverged.is_some(),
    })
}

fn opt(v: Option<f64>) -> String {
    v.map_or("not recorded".into(), |x| format!("{x}"))
}

fn header_lines(
    ctrl: &Controller,
    notes: &DesignNotes,
    prec: Precision,
    sizes: &[TableSize],
    total: usize,
    state_len: usize,
    coarsening: &Option<Coarsening>,
) -> Vec<String> {
    let mut h = vec![format!(
        "oism controller tables (oism export, oism {}), {}: Bejarano, Poznyak & Fridman (ACC 2007) min-max OISM.",
        env!("CARGO_PKG_VERSION"),
        prec.rust()
    )];
    let lambda = notes.lambda.as_ref().map_or("not recorded".into(), |l| {
        format!(
            "[{}]",
            l.iter()
                .map(|x| format!("{x:.6e}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    });
    let v_star = notes.costs.as_ref().and_then(|c| c.designed_value);
    h.push(format!(
        "design: lambda* = {lambda}; V* = {}; dt = {}; T = {}; q = {}; mu = {}",
        opt(v_star),
        ctrl.dt(),
        ctrl.config().horizon,
        opt(notes.q),
        opt(notes.mu)
    ));
    h.push(format!(
        "system: N = {} plants, n = {}, m = {}, p = {}; x(0) {}",
        ctrl.plant().n_plants(),
        ctrl.n(),
        ctrl.m(),
        ctrl.p(),
        if notes.x0.is_some() {
            "recorded (X0 in Rust, OISM_X0 in C)"
        } else {
            "not recorded"
        }
    ));
    h.push(format!(
        "tables ({} = {} bytes; offsets counted at {USIZE_BYTES} bytes, a 32-bit target):",
        prec.rust(),
        prec.bytes()
    ));
    let w = sizes.iter().map(|s| s.name.len()).max().unwrap_or(0);
    for s in sizes.iter().filter(|s| s.len > 0) {
        h.push(format!(
            "  {:<w$}  {:>9} entries  {:>10} bytes{}",
            s.name,
            s.len,
            s.bytes,
            if s.coarsenable { "  (time table)" } else { "" }
        ));
    }
    h.push(format!(
        "  {:<w$}  {:>9}          {:>10} bytes",
        "total", "", total
    ));
    h.push(format!(
        "state: {state_len} scalars of caller storage = {} bytes (RAM, not counted above)",
        state_len * prec.bytes()
    ));
    match coarsening {
        None => {}
        Some(c) => {
            h.push(format!(
                "coarsened to fit max_bytes = {} (full tables: {} bytes), time tables resampled (rows before -> after): {}",
                c.max_bytes,
                c.full_bytes,
                c.rows
                    .iter()
                    .map(|(n, a, b)| format!("{n} {a} -> {b}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
            match &c.accuracy {
                None => h.push(
                    "accuracy of the coarse tables: not measured (the file records no x(0))".into(),
                ),
                Some(a) => {
                    let cost = match (a.full_worst_cost, a.coarse_worst_cost) {
                        (Some(f), Some(k)) => format!(
                            "worst plant cost {k:.9e} (full tables {f:.9e}, relative change {:.3e})",
                            k / f - 1.0
                        ),
                        _ => "worst plant cost not recorded (no LQ weights in the file)".into(),
                    };
                    h.push(format!(
                        "accuracy of the coarse tables (f64 runs from x(0), gamma = 0, over T{}): {cost}; max|x - x_hat| after t_c = {:.4} s: {:.3e} (full tables {:.3e}); max|u_coarse - u_full| = {:.3e}",
                        if a.diverged { ", a run DIVERGED" } else { "" },
                        a.t_c,
                        a.coarse_error,
                        a.full_error,
                        a.max_du
                    ));
                }
            }
        }
    }
    h
}
