//! The tables as plain f64 data ([`Tables64`], walked once by both printers) and the Rust file.
use super::literal::{self, Precision};
use super::{DesignNotes, TableSize, USIZE_BYTES};
use oism_core::embedded::{ProfileView, Real, SwitchingLaw, TableView, Tables};
use std::fmt::Write as _;

/// A table, widened to f64.
#[derive(Clone, Debug)]
pub(crate) struct Table64 {
    pub t0: f64,
    pub h: f64,
    pub rows: usize,
    pub width: usize,
    pub values: Vec<f64>,
    pub slopes: Vec<f64>,
}

/// A profile, widened to f64.
#[derive(Clone, Debug)]
pub(crate) enum Profile64 {
    Constant(f64),
    Exp { c0: f64, c1: f64, rate: f64 },
    Table(Table64),
}

/// A finite-time window.
#[derive(Clone, Debug)]
pub(crate) struct Window64 {
    pub window: usize,
    pub spacing: usize,
    pub points: usize,
    pub residual_tol: f64,
    pub error_bound: f64,
}

/// `oism_core::embedded::Tables`, widened to f64 (exact for an f32 table).
#[derive(Clone, Debug)]
pub(crate) struct Tables64 {
    pub n: usize,
    pub m: usize,
    pub p: usize,
    pub dt: f64,
    pub horizon: f64,
    pub schedule: Table64,
    pub d: Table64,
    pub beta: Profile64,
    pub beta_fallback: Option<Profile64>,
    /// None: unit; Some(width): boundary layer.
    pub boundary_layer: Option<f64>,
    pub divergence_limit: f64,
    pub x_offsets: Vec<usize>,
    pub y_offsets: Vec<usize>,
    /// The plant's matrices, in `PlantTables` field order after the offsets.
    pub plant: Vec<(&'static str, Vec<f64>)>,
    /// `ObserverTables::l_gain`, `hold`.
    pub observer_pre: Vec<(&'static str, Vec<f64>)>,
    pub taylor: usize,
    /// `e_delta`, `gamma`, `phi_delta`.
    pub observer_dense: Vec<(&'static str, Vec<f64>)>,
    pub windows: Vec<Window64>,
    pub window_blocks: Vec<f64>,
    pub bound: Profile64,
    pub state_len: usize,
}

fn w<T: Real>(v: &[T]) -> Vec<f64> {
    v.iter().map(|x| x.to_f64()).collect()
}

fn table<T: Real>(t: &TableView<'_, T>) -> Table64 {
    Table64 {
        t0: t.t0.to_f64(),
        h: t.h.to_f64(),
        rows: t.rows,
        width: t.width,
        values: w(t.values),
        slopes: w(t.slopes),
    }
}

fn profile<T: Real>(p: &ProfileView<'_, T>) -> Profile64 {
    match p {
        ProfileView::Constant(c) => Profile64::Constant(c.to_f64()),
        ProfileView::Exp { c0, c1, rate } => Profile64::Exp {
            c0: c0.to_f64(),
            c1: c1.to_f64(),
            rate: rate.to_f64(),
        },
        ProfileView::Table(t) => Profile64::Table(table(t)),
    }
}

impl Tables64 {
    pub(crate) fn of<T: Real>(t: &Tables<'_, T>) -> Self {
        let pl = &t.plant;
        let ob = &t.observer;
        Tables64 {
            n: t.n,
            m: t.m,
            p: t.p,
            dt: t.dt.to_f64(),
            horizon: t.horizon.to_f64(),
            schedule: table(&t.schedule),
            d: table(&t.d),
            beta: profile(&t.beta),
            beta_fallback: t.beta_fallback.as_ref().map(profile),
            boundary_layer: match t.switching {
                SwitchingLaw::Unit => None,
                SwitchingLaw::BoundaryLayer { width } => Some(width.to_f64()),
            },
            divergence_limit: t.divergence_limit.to_f64(),
            x_offsets: pl.x_offsets.to_vec(),
            y_offsets: pl.y_offsets.to_vec(),
            plant: vec![
                ("a_blocks", w(pl.a_blocks)),
                ("c_blocks", w(pl.c_blocks)),
                ("b", w(pl.b)),
                ("g", w(pl.g)),
                ("gc", w(pl.gc)),
                ("gca", w(pl.gca)),
                ("cb", w(pl.cb)),
                ("atb", w(pl.atb)),
            ],
            observer_pre: vec![("l_gain", w(ob.l_gain)), ("hold", w(ob.hold))],
            taylor: ob.taylor,
            observer_dense: vec![
                ("e_delta", w(ob.e_delta)),
                ("gamma", w(ob.gamma)),
                ("phi_delta", w(ob.phi_delta)),
            ],
            windows: ob
                .windows
                .iter()
                .map(|x| Window64 {
                    window: x.window,
                    spacing: x.spacing,
                    points: x.points,
                    residual_tol: x.residual_tol.to_f64(),
                    error_bound: x.error_bound.to_f64(),
                })
                .collect(),
            window_blocks: w(ob.window_blocks),
            bound: profile(&ob.bound),
            state_len: t.state_len(),
        }
    }

    /// Every array, in `Tables` order, with its size at `prec`.
    pub(crate) fn sizes(&self, prec: Precision) -> Vec<TableSize> {
        let s = prec.bytes();
        let mut out = vec![];
        {
            let mut num = |name: String, len: usize, coarsenable: bool| {
                out.push(TableSize {
                    name,
                    len,
                    bytes: len * s,
                    coarsenable,
                })
            };
            let tab = |name: &str, t: &Table64, num: &mut dyn FnMut(String, usize, bool)| {
                num(format!("{name}.values"), t.values.len(), t.rows > 1);
                num(format!("{name}.slopes"), t.slopes.len(), t.rows > 1);
            };
            tab("schedule", &self.schedule, &mut num);
            tab("d", &self.d, &mut num);
            for (name, p) in self.profiles() {
                if let Profile64::Table(t) = p {
                    tab(&name, t, &mut num);
                }
            }
            for (name, v) in &self.plant {
                num(format!("plant.{name}"), v.len(), false);
            }
            for (name, v) in self.observer_pre.iter().chain(&self.observer_dense) {
                num(format!("observer.{name}"), v.len(), false);
            }
            num(
                "observer.window_blocks".into(),
                self.window_blocks.len(),
                false,
            );
        }
        let window_bytes = {
            // 3 usize + 2 scalars, padded to the larger alignment.
            let raw = 3 * USIZE_BYTES + 2 * s;
            let al = USIZE_BYTES.max(s);
            raw.div_ceil(al) * al
        };
        out.push(TableSize {
            name: "observer.windows".into(),
            len: self.windows.len(),
            bytes: self.windows.len() * window_bytes,
            coarsenable: false,
        });
        for (name, v) in [
            ("plant.x_offsets", &self.x_offsets),
            ("plant.y_offsets", &self.y_offsets),
        ] {
            out.push(TableSize {
                name: name.into(),
                len: v.len(),
                bytes: v.len() * USIZE_BYTES,
                coarsenable: false,
            });
        }
        out
    }

    /// The profiles with their paths: beta, beta_fallback, observer.bound.
    pub(crate) fn profiles(&self) -> Vec<(String, &Profile64)> {
        let mut v = vec![("beta".to_string(), &self.beta)];
        if let Some(b) = &self.beta_fallback {
            v.push(("beta_fallback".into(), b));
        }
        v.push(("observer.bound".into(), &self.bound));
        v
    }
}

/// The static name of a table path: `schedule.values` → `SCHEDULE_VALUES`.
pub(crate) fn static_name(path: &str) -> String {
    path.replace('.', "_").to_uppercase()
}

/// Numbers, `per_line` a line, each through `lit`.
pub(crate) fn numbers(v: &[f64], lit: impl Fn(f64) -> String, indent: &str) -> String {
    let mut s = String::new();
    for chunk in v.chunks(4) {
        s.push_str(indent);
        let parts: Vec<String> = chunk.iter().map(|x| lit(*x)).collect();
        s.push_str(&parts.join(", "));
        s.push_str(",\n");
    }
    s
}

const E: &str = "oism_core::embedded";

struct RustFile<'a> {
    prec: Precision,
    out: String,
    ty: &'a str,
}

impl RustFile<'_> {
    fn lit(&self, v: f64) -> String {
        literal::rust(v, self.prec)
    }
    /// A static array; its reference expression.
    fn array(&mut self, path: &str, v: &[f64]) -> String {
        if v.is_empty() {
            return "&[]".into();
        }
        let name = static_name(path);
        let prec = self.prec;
        let _ = writeln!(
            self.out,
            "static {name}: [{}; {}] = [\n{}];",
            self.ty,
            v.len(),
            numbers(v, |x| literal::rust(x, prec), "    ")
        );
        format!("&{name}")
    }
    fn table(&mut self, path: &str, t: &Table64) -> String {
        let values = self.array(&format!("{path}.values"), &t.values);
        let slopes = self.array(&format!("{path}.slopes"), &t.slopes);
        format!(
            "{E}::TableView {{ t0: {}, h: {}, rows: {}, width: {}, values: {values}, slopes: {slopes} }}",
            self.lit(t.t0),
            self.lit(t.h),
            t.rows,
            t.width
        )
    }
    fn profile(&mut self, path: &str, p: &Profile64) -> String {
        match p {
            Profile64::Constant(c) => format!("{E}::ProfileView::Constant({})", self.lit(*c)),
            Profile64::Exp { c0, c1, rate } => format!(
                "{E}::ProfileView::Exp {{ c0: {}, c1: {}, rate: {} }}",
                self.lit(*c0),
                self.lit(*c1),
                self.lit(*rate)
            ),
            Profile64::Table(t) => format!("{E}::ProfileView::Table({})", self.table(path, t)),
        }
    }
}

/// The Rust file: header comment, `static` arrays, `pub static CONTROLLER`, `STATE_LEN`, the
/// sizes as constants, and the design's x(0) and x̃(0) where known.
pub(crate) fn file(
    t: &Tables64,
    prec: Precision,
    header: &[String],
    notes: &DesignNotes,
    n: usize,
) -> String {
    let ty = prec.rust();
    let mut f = RustFile {
        prec,
        out: String::new(),
        ty,
    };
    for l in header {
        let _ = writeln!(f.out, "// {l}");
    }
    let _ = writeln!(
        f.out,
        "//\n// Generated by `oism export --rust`: do not edit. `include!` it in a module; it needs\n// the crate `oism_core` (no default features suffice: no allocator, no std).\n"
    );
    let schedule = f.table("schedule", &t.schedule);
    let d = f.table("d", &t.d);
    let beta = f.profile("beta", &t.beta);
    let beta_fallback = match &t.beta_fallback {
        None => "None".to_string(),
        Some(p) => format!("Some({})", f.profile("beta_fallback", p)),
    };
    let switching = match t.boundary_layer {
        None => format!("{E}::SwitchingLaw::Unit"),
        Some(wd) => format!(
            "{E}::SwitchingLaw::BoundaryLayer {{ width: {} }}",
            f.lit(wd)
        ),
    };
    let xo = usizes(&mut f.out, "PLANT_X_OFFSETS", &t.x_offsets);
    let yo = usizes(&mut f.out, "PLANT_Y_OFFSETS", &t.y_offsets);
    let plant: Vec<String> = t
        .plant
        .iter()
        .map(|(name, v)| format!("{name}: {}", f.array(&format!("plant.{name}"), v)))
        .collect();
    let pre: Vec<String> = t
        .observer_pre
        .iter()
        .map(|(name, v)| format!("{name}: {}", f.array(&format!("observer.{name}"), v)))
        .collect();
    let dense: Vec<String> = t
        .observer_dense
        .iter()
        .map(|(name, v)| format!("{name}: {}", f.array(&format!("observer.{name}"), v)))
        .collect();
    let windows = if t.windows.is_empty() {
        "&[]".to_string()
    } else {
        let items: Vec<String> = t
            .windows
            .iter()
            .map(|x| {
                format!(
                    "    {E}::WindowTable {{ window: {}, spacing: {}, points: {}, residual_tol: {}, error_bound: {} }},\n",
                    x.window,
                    x.spacing,
                    x.points,
                    f.lit(x.residual_tol),
                    f.lit(x.error_bound)
                )
            })
            .collect();
        let _ = writeln!(
            f.out,
            "static OBSERVER_WINDOWS: [{E}::WindowTable<{ty}>; {}] = [\n{}];",
            t.windows.len(),
            items.concat()
        );
        "&OBSERVER_WINDOWS".into()
    };
    let blocks = f.array("observer.window_blocks", &t.window_blocks);
    let bound = f.profile("observer.bound", &t.bound);
    let _ = writeln!(
        f.out,
        "/// The controller: pass it to `oism_core::embedded` (`State::new`, `step`).\npub static CONTROLLER: {E}::Tables<'static, {ty}> = {E}::Tables {{\n    n: {},\n    m: {},\n    p: {},\n    dt: {},\n    horizon: {},\n    schedule: {schedule},\n    d: {d},\n    beta: {beta},\n    beta_fallback: {beta_fallback},\n    switching: {switching},\n    divergence_limit: {},\n    plant: {E}::PlantTables {{\n        x_offsets: {xo},\n        y_offsets: {yo},\n        {},\n    }},\n    observer: {E}::ObserverTables {{\n        {},\n        taylor: {},\n        {},\n        windows: {windows},\n        window_blocks: {blocks},\n        bound: {bound},\n    }},\n}};\n",
        t.n,
        t.m,
        t.p,
        f.lit(t.dt),
        f.lit(t.horizon),
        f.lit(t.divergence_limit),
        plant.join(",\n        "),
        pre.join(",\n        "),
        t.taylor,
        dense.join(",\n        "),
    );
    let _ = writeln!(
        f.out,
        "/// Scalars of caller storage for the state (`CONTROLLER.state_len()`).\npub const STATE_LEN: usize = {};\n/// n̄, m, p̄.\npub const N: usize = {};\n/// See [`N`].\npub const M: usize = {};\n/// See [`N`].\npub const P: usize = {};",
        t.state_len, t.n, t.m, t.p
    );
    let xs = |name: &str, doc: &str, v: &[f64]| {
        format!(
            "/// {doc}\npub const {name}: [{ty}; {n}] = [\n{}];\n",
            numbers(v, |x| literal::rust(x, prec), "    ")
        )
    };
    if let Some(x0) = &notes.x0 {
        f.out.push_str(&xs("X0", "The design's nominal x(0).", x0));
    }
    let xt0 = notes.x_tilde0.clone().unwrap_or_else(|| vec![0.0; n]);
    f.out.push_str(&xs(
        "X_TILDE0",
        "The observer's initial estimate x̃(0) of the design.",
        &xt0,
    ));
    f.out
}

fn usizes(out: &mut String, name: &str, v: &[usize]) -> String {
    let items: Vec<String> = v.iter().map(|x| x.to_string()).collect();
    let _ = writeln!(
        out,
        "static {name}: [usize; {}] = [{}];",
        v.len(),
        items.join(", ")
    );
    format!("&{name}")
}
