//! The options of a controller's gains as serde data (`oism.Controller(gains=...)`, a
//! configuration's `[controller.gains]`), nested along the parts of the method
//! (docs/method.md §3–§5):
//!
//! ```text
//! {
//!   "preset": "auto" | "paper",                      // the base the rest overrides
//!   "observer": {
//!     "coordinates": "sliding_compensated" | "paper",
//!     "L": [[..], ..],                                // the Luenberger gain, n̄ × p̄
//!     "tau": 0.01, "filter_order": 2, "lag_compensation": false,
//!     "estimator": {"kind": "auto"}
//!                | {"kind": "finite_time", "t_c": .., "noise": ..}
//!                | {"kind": "unit_vector", "M": profile(s), "delta_term": .., "margin": .., "floor": ..}
//!                | {"kind": "super_twisting", "alpha": profile(s), "lambda": profile(s),
//!                   "delta_term": .., "margin": .., "floor": ..}
//!                | {"kind": "differentiator", "lipschitz": profile, "margin": .., "floor": ..}
//!   },
//!   "sliding": {"beta": profile, "eps_s": .., "margin": ..,
//!               "switching": {"law": "unit"} | {"law": "boundary_layer", "width": 1.0}},
//!   "bound": {"kind": "envelope" | "lyapunov", "kappa": .., "eta": .., "time_varying": true},
//!   "divergence_limit": 1e12
//! }
//! ```
//!
//! Every key is optional (absent: the preset's value) and an unknown key is an error. A gain
//! profile is a number (constant), `{"c0", "c1", "rate"}` (c0 + c1 e^{−rate t}), `{"h",
//! "values"[, "t0"]}` (a table) or the tagged form a report shows (`{"constant": c}`, `{"exp":
//! {..}}`, `{"table": {..}}`). [`report`] gives the values a tuning chose in the same shape
//! (plus `"diagnostics"`), so a report's parts are valid options.
//!
//! The flat keys of earlier releases (`{"tau": .., "M": .., "u1": ..}`) are translated by
//! [`GainOptions::from_value`] and reported as [`Deprecation`]s (one release).
use super::spec::{Bound, BoundKind, ControllerSpec, InjectionKind};
use super::Gains;
use nalgebra::DMatrix;
use oism_core::{ControllerConfig, Coordinates, Error, Profile, Result, Switching, Table};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// The base the options override.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// [`ControllerSpec::new`]: the finite-time observer, time-varying gains.
    #[default]
    Auto,
    /// [`ControllerSpec::paper`]: the paper's realisation.
    Paper,
}

/// The options of `gains=` (every part optional).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainOptions {
    /// The base.
    #[serde(default)]
    pub preset: Preset,
    /// The observer (docs/method.md §4).
    #[serde(default)]
    pub observer: ObserverOptions,
    /// The sliding mode (docs/method.md §3).
    #[serde(default)]
    pub sliding: SlidingOptions,
    /// The decaying bound on the observer's error that the gains follow.
    #[serde(default)]
    pub bound: BoundOptions,
    /// Divergence threshold of the loop.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub divergence_limit: Option<f64>,
}

/// The observer's options.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverOptions {
    /// Coordinates of the estimate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coordinates: Option<Coordinates>,
    /// The Luenberger gain L (n̄×p̄, rows).
    #[serde(rename = "L", default, skip_serializing_if = "Option::is_none")]
    pub l_gain: Option<Vec<Vec<f64>>>,
    /// Filter time constant τ (> dt).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau: Option<f64>,
    /// Filter stages (0..=8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub filter_order: Option<usize>,
    /// Lag compensation of the filter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag_compensation: Option<bool>,
    /// The estimator and its own parameters.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<Estimator>,
}

/// One variant per estimator, each with only its own parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Estimator {
    /// The finite-time estimator in sliding-compensated coordinates, the unit vector in the
    /// paper's.
    Auto,
    /// The finite-time estimate from a window of outputs.
    FiniteTime {
        /// The designed convergence time t_c (s, > 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_c: Option<f64>,
        /// The output noise σ that t_c is designed for (≥ 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        noise: Option<f64>,
    },
    /// The paper's unit vector injection.
    UnitVector {
        /// M_k(t): one profile or one per hierarchy level.
        #[serde(rename = "M", default, skip_serializing_if = "Option::is_none")]
        m: Option<Profiles>,
        /// Include the δ-term `|CÃ^{k−1}B|·2β` in M_k.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        delta_term: Option<bool>,
        /// Relative margin on M_k's bound (≥ 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        margin: Option<f64>,
        /// Additive floor of M_k (≥ 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        floor: Option<f64>,
    },
    /// Super-twisting.
    SuperTwisting {
        /// α_k(t).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        alpha: Option<Profiles>,
        /// λ_k(t).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lambda: Option<Profiles>,
        /// Include the δ-term.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        delta_term: Option<bool>,
        /// Relative margin on α_k's bound.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        margin: Option<f64>,
        /// Additive floor of α_k.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        floor: Option<f64>,
    },
    /// Levant's differentiator.
    Differentiator {
        /// L(t).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lipschitz: Option<GainProfile>,
        /// Relative margin on L(t)'s bound.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        margin: Option<f64>,
        /// Additive floor of L(t).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        floor: Option<f64>,
    },
}

/// The sliding mode's options.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlidingOptions {
    /// β(t).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta: Option<GainProfile>,
    /// ε_s in β (≥ 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eps_s: Option<f64>,
    /// Relative margin on β's bound (≥ 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub margin: Option<f64>,
    /// The law of u1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub switching: Option<SwitchingLaw>,
}

/// The law of u1 (docs/sliding.md).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "law", rename_all = "snake_case", deny_unknown_fields)]
pub enum SwitchingLaw {
    /// The paper's `−β unit(s)` (a struct variant, so that `deny_unknown_fields` refuses a
    /// `width` given with it: serde ignores extra fields of a unit variant).
    Unit {},
    /// `−β s / max(|s|, φ)`, φ = width·β(t)·dt, width ≥ 0.5.
    BoundaryLayer {
        /// φ in units of β(t)·dt (default 1).
        #[serde(default = "one")]
        width: f64,
    },
}

fn one() -> f64 {
    1.0
}

impl From<SwitchingLaw> for Switching {
    fn from(s: SwitchingLaw) -> Self {
        match s {
            SwitchingLaw::Unit {} => Switching::Unit,
            SwitchingLaw::BoundaryLayer { width } => Switching::BoundaryLayer { width },
        }
    }
}

impl From<Switching> for SwitchingLaw {
    fn from(s: Switching) -> Self {
        match s {
            Switching::Unit => SwitchingLaw::Unit {},
            Switching::BoundaryLayer { width } => SwitchingLaw::BoundaryLayer { width },
        }
    }
}

/// The bound's options.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundOptions {
    /// How the bound is obtained.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<BoundKind>,
    /// κ of `κ e^{−ηt} r0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kappa: Option<f64>,
    /// η of `κ e^{−ηt} r0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta: Option<f64>,
    /// Gains following the bound (false: constant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_varying: Option<bool>,
}

/// A gain profile in any of its input forms (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ProfileInput", into = "Profile")]
pub struct GainProfile(pub Profile);

impl From<GainProfile> for Profile {
    fn from(p: GainProfile) -> Self {
        p.0
    }
}

/// One profile, or one per hierarchy level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Profiles {
    /// The same for every level.
    One(GainProfile),
    /// One per level.
    Each(Vec<GainProfile>),
}

impl Profiles {
    fn to_vec(&self) -> Vec<Profile> {
        match self {
            Profiles::One(p) => vec![p.0.clone()],
            Profiles::Each(ps) => ps.iter().map(|p| p.0.clone()).collect(),
        }
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum ProfileInput {
    Number(f64),
    Tagged(Tagged),
    Exp(ExpInput),
    Table(TableInput),
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum Tagged {
    Constant(f64),
    Exp(ExpInput),
    Table(TaggedTable),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ExpInput {
    #[serde(default)]
    c0: f64,
    c1: f64,
    rate: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TableInput {
    #[serde(default)]
    t0: f64,
    h: Option<f64>,
    values: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TaggedTable {
    #[serde(default)]
    t0: f64,
    h: f64,
    #[serde(default = "one_usize")]
    width: usize,
    values: Vec<f64>,
    #[serde(default)]
    slopes: Vec<f64>,
}

fn one_usize() -> usize {
    1
}

const PROFILE_FORMS: &str =
    "must be a number, {\"c0\", \"c1\", \"rate\"}, {\"h\", \"values\"[, \"t0\"]} or a profile as reported in ctrl.gains";

impl TryFrom<ProfileInput> for GainProfile {
    type Error = String;
    fn try_from(p: ProfileInput) -> std::result::Result<Self, String> {
        let table = |t0: f64, h: f64, width: usize, values: Vec<f64>, slopes: Vec<f64>| {
            if !(h.is_finite() && h > 0.0) {
                return Err(format!("`h` must be > 0, got {h}"));
            }
            let t = Table::new(t0, h, width, values).map_err(|e| e.to_string())?;
            if slopes.is_empty() {
                Ok(t)
            } else {
                t.with_slopes(slopes).map_err(|e| e.to_string())
            }
        };
        let exp = |e: ExpInput| Profile::Exp {
            c0: e.c0,
            c1: e.c1,
            rate: e.rate,
        };
        Ok(GainProfile(match p {
            ProfileInput::Number(c) | ProfileInput::Tagged(Tagged::Constant(c)) => {
                Profile::Constant(c)
            }
            ProfileInput::Exp(e) | ProfileInput::Tagged(Tagged::Exp(e)) => exp(e),
            ProfileInput::Table(t) => {
                // One value needs no step.
                let h = match (t.h, t.values.len()) {
                    (Some(h), _) => h,
                    (None, 1) => 1.0,
                    (None, _) => return Err("`h` is missing".into()),
                };
                Profile::Table(table(t.t0, h, 1, t.values, vec![])?)
            }
            ProfileInput::Tagged(Tagged::Table(t)) => {
                Profile::Table(table(t.t0, t.h, t.width, t.values, t.slopes)?)
            }
        }))
    }
}

/// A gain profile from JSON, named `name` in its error.
pub fn profile(v: &Value, name: &str) -> Result<Profile> {
    let p = serde_json::from_value::<GainProfile>(v.clone())
        .map_err(|e| Error::value(name, profile_message(&e.to_string())))?
        .0;
    p.validate(name)?;
    Ok(p)
}

/// serde's message for an untagged enum says only that nothing matched: give the forms.
fn profile_message(e: &str) -> String {
    if e.contains("did not match any variant") {
        PROFILE_FORMS.into()
    } else {
        e.to_string()
    }
}

/// A flat key of earlier releases, translated (one release; the bindings warn).
#[derive(Clone, Debug, PartialEq)]
pub struct Deprecation {
    /// The old key (`"tau"`).
    pub old: String,
    /// Its path now (`"observer.tau"`), or None if it has no effect with the chosen estimator.
    pub new: Option<String>,
}

/// How a flat key that has no effect (another estimator's parameter) is still checked: as a
/// value of its type, as before.
#[derive(Clone, Copy)]
enum Check {
    Profiles,
    Profile,
    Bool,
    Number,
    Positive,
    NonNegative,
}

/// Where a flat key of earlier releases went.
#[derive(Clone, Copy)]
enum Moved {
    /// To one nested path.
    To(&'static str),
    /// To `observer.estimator.<name>` of the estimators that own it (with another estimator
    /// it has no effect, but is checked).
    Estimator(&'static [&'static str], &'static str, Check),
    /// `injection`: `observer.estimator.kind`, set once the parameters are placed.
    Kind,
    /// `u1`, `u1_width`: this field of `sliding.switching`.
    Switching(&'static str),
}

const HIERARCHY: &[&str] = &["unit_vector", "super_twisting"];
const MARGINS: &[&str] = &["unit_vector", "super_twisting", "differentiator"];

/// The flat keys of earlier releases and where each went: the one table of the translation
/// (input keys, their notes, the names of their errors, and the flat report's estimator keys).
const FLAT: &[(&str, Moved)] = &[
    ("preset", Moved::To("preset")),
    ("beta", Moved::To("sliding.beta")),
    (
        "M",
        Moved::Estimator(&["unit_vector"], "M", Check::Profiles),
    ),
    ("L", Moved::To("observer.L")),
    ("tau", Moved::To("observer.tau")),
    ("filter_order", Moved::To("observer.filter_order")),
    ("injection", Moved::Kind),
    ("coordinates", Moved::To("observer.coordinates")),
    ("bound", Moved::To("bound.kind")),
    ("time_varying", Moved::To("bound.time_varying")),
    ("lag_compensation", Moved::To("observer.lag_compensation")),
    (
        "delta_term",
        Moved::Estimator(HIERARCHY, "delta_term", Check::Bool),
    ),
    ("eps_s", Moved::To("sliding.eps_s")),
    ("beta_margin", Moved::To("sliding.margin")),
    (
        "m_margin",
        Moved::Estimator(MARGINS, "margin", Check::Number),
    ),
    ("m_floor", Moved::Estimator(MARGINS, "floor", Check::Number)),
    ("kappa", Moved::To("bound.kappa")),
    ("eta", Moved::To("bound.eta")),
    (
        "st_alpha",
        Moved::Estimator(&["super_twisting"], "alpha", Check::Profiles),
    ),
    (
        "st_lambda",
        Moved::Estimator(&["super_twisting"], "lambda", Check::Profiles),
    ),
    (
        "lipschitz",
        Moved::Estimator(&["differentiator"], "lipschitz", Check::Profile),
    ),
    ("divergence_limit", Moved::To("divergence_limit")),
    (
        "t_c",
        Moved::Estimator(&["finite_time"], "t_c", Check::Positive),
    ),
    (
        "noise",
        Moved::Estimator(&["finite_time"], "noise", Check::NonNegative),
    ),
    ("u1", Moved::Switching("law")),
    ("u1_width", Moved::Switching("width")),
];

/// The flat keys of earlier releases (the keys of the translation table).
pub const LEGACY_KEYS: &[&str] = &{
    let mut keys = [""; FLAT.len()];
    let mut i = 0;
    while i < FLAT.len() {
        keys[i] = FLAT[i].0;
        i += 1;
    }
    keys
};

fn moved(key: &str) -> Option<Moved> {
    FLAT.iter().find(|(k, _)| *k == key).map(|(_, m)| *m)
}

/// Where a flat key went, `None` for the estimator's own parameters (their path depends on
/// the estimator, see [`estimator_key`]).
fn legacy_path(key: &str) -> Option<&'static str> {
    match moved(key)? {
        Moved::To(path) => Some(path),
        Moved::Kind => Some("observer.estimator.kind"),
        Moved::Switching(_) => Some("sliding.switching"),
        Moved::Estimator(..) => None,
    }
}

/// The estimators that own a flat key and its name there.
fn estimator_key(key: &str) -> Option<(&'static [&'static str], &'static str)> {
    match moved(key)? {
        Moved::Estimator(owners, name, _) => Some((owners, name)),
        _ => None,
    }
}

/// Whether a `gains=` object is in the flat form of earlier releases (a key only it has, or
/// `"bound"` as a name rather than an object).
pub fn is_legacy(o: &Map<String, Value>) -> bool {
    o.iter().any(|(k, v)| {
        (k == "bound" && v.is_string())
            || (LEGACY_KEYS.contains(&k.as_str())
                && !matches!(k.as_str(), "preset" | "divergence_limit" | "bound"))
    })
}

fn insert(root: &mut Map<String, Value>, path: &str, v: Value) {
    let mut parts: Vec<&str> = path.split('.').collect();
    let last = parts.pop().unwrap_or(path);
    let mut o = root;
    for p in parts {
        o = o
            .entry(p)
            .or_insert_with(|| Value::Object(Map::new()))
            .as_object_mut()
            .expect("the paths nest objects");
    }
    o.insert(last.to_string(), v);
}

/// The flat form of earlier releases in the nested form, with where each key went.
fn translate(o: &Map<String, Value>) -> Result<(Value, Vec<Deprecation>)> {
    for k in o.keys() {
        if !LEGACY_KEYS.contains(&k.as_str()) {
            return Err(Error::value(
                "gains",
                format!("unknown key {k:?}; the keys are preset, observer, sliding, bound, divergence_limit"),
            ));
        }
    }
    let mut root = Map::new();
    let mut notes = Vec::new();
    let paper = o.get("preset").and_then(Value::as_str) == Some("paper");
    // The estimator its parameters belong to: the one named, or the one "auto" resolves to.
    let named = o.get("injection").and_then(Value::as_str);
    let coordinates_paper = match o.get("coordinates").and_then(Value::as_str) {
        Some(c) => c == "paper",
        None => paper,
    };
    let kind = match named {
        Some("auto") | None if coordinates_paper => "unit_vector",
        Some("auto") | None => "finite_time",
        Some(k) => k,
    };
    let mut has_params = false;
    for (k, v) in o {
        match moved(k) {
            Some(Moved::To(path)) => {
                insert(&mut root, path, v.clone());
                notes.push(Deprecation {
                    old: k.clone(),
                    new: (path != k).then(|| path.to_string()),
                });
            }
            Some(Moved::Estimator(owners, name, check)) => {
                let new = if owners.contains(&kind) {
                    insert(&mut root, &format!("observer.estimator.{name}"), v.clone());
                    has_params = true;
                    Some(format!("observer.estimator.{name} (kind {kind:?})"))
                } else {
                    // No effect with this estimator, but checked as before.
                    check_unused(k, check, v)?;
                    None
                };
                notes.push(Deprecation {
                    old: k.clone(),
                    new,
                });
            }
            // The estimator's kind and u1 once the rest is placed (below).
            Some(Moved::Kind | Moved::Switching(_)) | None => {}
        }
    }
    if has_params || named.is_some() {
        // "auto" stays "auto" unless parameters of the estimator it resolves to were given.
        let k = if named == Some("auto") && !has_params {
            "auto"
        } else {
            kind
        };
        insert(&mut root, "observer.estimator.kind", Value::from(k));
        if let Some(n) = named {
            notes.push(Deprecation {
                old: "injection".into(),
                new: Some(format!("observer.estimator.kind = {n:?}")),
            });
        }
    }
    // u1 names the law, u1_width the boundary layer's width.
    let (u1, width) = (o.get("u1"), o.get("u1_width"));
    if u1.is_some() || width.is_some() {
        let law = match u1 {
            None => "boundary_layer",
            Some(Value::String(s)) if s == "unit" || s == "boundary_layer" => s.as_str(),
            Some(other) => {
                return Err(Error::value(
                    "gains.u1",
                    format!("must be one of [\"boundary_layer\", \"unit\"], got {other}"),
                ))
            }
        };
        if law == "unit" && width.is_some() {
            return Err(Error::value(
                "gains.u1_width",
                "applies to u1 = \"boundary_layer\" only (gains.u1 is \"unit\")",
            ));
        }
        let mut s = Map::new();
        s.insert("law".into(), Value::from(law));
        if let Some(w) = width {
            s.insert("width".into(), w.clone());
        }
        insert(&mut root, "sliding.switching", Value::Object(s));
        for (k, m) in FLAT {
            if let (Moved::Switching(field), true) = (m, o.contains_key(*k)) {
                notes.push(Deprecation {
                    old: (*k).into(),
                    new: Some(format!("sliding.switching.{field}")),
                });
            }
        }
    }
    Ok((Value::Object(root), notes))
}

/// A flat key of another estimator's than the one in use: still a value of its type.
fn check_unused(k: &str, check: Check, v: &Value) -> Result<()> {
    let name = format!("gains.{k}");
    let err = |e: serde_json::Error| Error::value(&name, profile_message(&e.to_string()));
    let number = |ok: fn(f64) -> bool| -> Result<()> {
        let x = serde_json::from_value::<f64>(v.clone()).map_err(err)?;
        if ok(x) {
            Ok(())
        } else {
            Err(Error::value(&name, format!("out of range, got {x}")))
        }
    };
    match check {
        Check::Profiles => {
            let ps = serde_json::from_value::<Profiles>(v.clone()).map_err(err)?;
            if ps.to_vec().is_empty() {
                return Err(Error::value(&name, "must not be empty"));
            }
            for (i, p) in ps.to_vec().iter().enumerate() {
                p.validate(&format!("{name}[{i}]"))?;
            }
            Ok(())
        }
        Check::Profile => profile(v, &name).map(|_| ()),
        Check::Bool => serde_json::from_value::<bool>(v.clone())
            .map(|_| ())
            .map_err(err),
        Check::Number => number(|_| true),
        Check::Positive => number(|x| x.is_finite() && x > 0.0),
        Check::NonNegative => number(|x| x.is_finite() && x >= 0.0),
    }
}

/// The flat key a nested path came from, for naming an error in a flat object's terms.
fn legacy_name(path: &str, notes: &[Deprecation]) -> Option<String> {
    notes.iter().find_map(|d| {
        let new = d.new.as_deref()?;
        let new = new.split(' ').next().unwrap_or(new);
        (new == path).then(|| d.old.clone())
    })
}

/// The path (`"tau"`, `"estimator.M"`, `""` for the value itself) and message of the first
/// error of `v` as a `T` (None if it is one). The fields of an internally tagged variant (the
/// estimator, the switching law) are tried one at a time, since serde reads such a variant
/// from a buffer that keeps no path.
fn field_error<T: serde::de::DeserializeOwned>(v: &Value) -> Option<(String, String)> {
    let e = serde_path_to_error::deserialize::<_, Option<T>>(v.clone()).err()?;
    let message = profile_message(&e.inner().to_string());
    let mut path = e.path().to_string();
    if path == "." {
        path.clear();
    }
    let at = if path.is_empty() {
        Some(v)
    } else {
        path.split('.').try_fold(v, |v, k| v.get(k))
    };
    let deeper = at.and_then(|at| match path.rsplit('.').next().unwrap_or("") {
        "estimator" => tagged_field::<Estimator>(at, "kind"),
        "switching" => tagged_field::<SwitchingLaw>(at, "law"),
        _ => None,
    });
    if let Some(f) = deeper {
        path = format!("{path}.{f}");
    }
    Some((path, message))
}

/// The first field of an internally tagged object `{tag: .., ..}` that fails on its own (the
/// tag itself if the variant is unknown).
fn tagged_field<T: serde::de::DeserializeOwned>(v: &Value, tag: &str) -> Option<String> {
    let o = v.as_object()?;
    let t = o.get(tag)?;
    let with = |field: Option<(&String, &Value)>| {
        let mut one = Map::new();
        one.insert(tag.into(), t.clone());
        if let Some((k, x)) = field {
            one.insert(k.clone(), x.clone());
        }
        serde_json::from_value::<T>(Value::Object(one)).is_err()
    };
    if with(None) {
        return Some(tag.into());
    }
    o.iter()
        .filter(|(k, _)| *k != tag)
        .find(|&f| with(Some(f)))
        .map(|(k, _)| k.clone())
}

impl GainOptions {
    /// From JSON: the nested form, or the flat form of earlier releases (translated; the
    /// second value says where each flat key went — empty for the nested form). An unknown
    /// key, a wrong type or a bad profile is an error named by its field's full path
    /// (`gains.observer.tau`; in a flat object, the flat key it came from).
    pub fn from_value(v: &Value) -> Result<(Self, Vec<Deprecation>)> {
        let o = match v {
            Value::Object(o) => o,
            Value::String(s) => {
                let preset = match s.as_str() {
                    "auto" => Preset::Auto,
                    "paper" => Preset::Paper,
                    _ => {
                        return Err(Error::value(
                            "gains",
                            format!("must be one of [\"auto\", \"paper\"], got {v}"),
                        ))
                    }
                };
                return Ok((
                    GainOptions {
                        preset,
                        ..Default::default()
                    },
                    vec![],
                ));
            }
            _ => {
                return Err(Error::value(
                    "gains",
                    "must be \"auto\", \"paper\" or a dict of options",
                ))
            }
        };
        let (nested, notes) = if is_legacy(o) {
            translate(o)?
        } else {
            (v.clone(), vec![])
        };
        // An error names its field: `gains.<path>` (the flat key it came from in a flat object).
        let name = |path: &str| {
            if notes.is_empty() {
                return format!("gains.{path}");
            }
            if let Some(k) = legacy_name(path, &notes) {
                return format!("gains.{k}");
            }
            let part = path.split('.').next().unwrap_or(path);
            let flat = notes.iter().map(|d| d.old.as_str()).find(|k| {
                legacy_path(k).is_some_and(|p| p.split('.').next() == Some(part))
                    || (part == "observer" && estimator_key(k).is_some())
            });
            match flat {
                Some(k) => format!("gains.{k}"),
                None => format!("gains.{part}"),
            }
        };
        let Value::Object(n) = &nested else {
            unreachable!("translate returns an object")
        };
        for k in n.keys() {
            if !["preset", "observer", "sliding", "bound", "divergence_limit"].contains(&k.as_str())
            {
                return Err(Error::value(
                    "gains",
                    format!("unknown key {k:?}; the keys are preset, observer, sliding, bound, divergence_limit"),
                ));
            }
        }
        let part = |k: &str| n.get(k).cloned().unwrap_or(Value::Null);
        let de = |k: &str| -> Result<()> {
            let v = part(k);
            let r = match k {
                "preset" => field_error::<Preset>(&v),
                "observer" => field_error::<ObserverOptions>(&v),
                "sliding" => field_error::<SlidingOptions>(&v),
                "bound" => field_error::<BoundOptions>(&v),
                _ => field_error::<f64>(&v),
            };
            match r {
                None => Ok(()),
                Some((path, message)) if path.is_empty() => Err(Error::value(&name(k), message)),
                Some((path, message)) => Err(Error::value(&name(&format!("{k}.{path}")), message)),
            }
        };
        // Each part on its own first, so that an error names its field.
        for k in ["preset", "observer", "sliding", "bound", "divergence_limit"] {
            de(k)?;
        }
        let opts: GainOptions = serde_json::from_value(nested)
            .map_err(|e| Error::value("gains", profile_message(&e.to_string())))?;
        Ok((opts, notes))
    }

    /// The spec for a bound q, μ, dt and τ (the `tau=` argument, None if not given) on a system
    /// of n̄ states and p̄ outputs: the preset's with these options over it. A value out of
    /// range is an error named `gains.<path>`.
    pub fn spec(
        &self,
        q: Bound,
        mu: f64,
        dt: f64,
        tau: Option<f64>,
        n: usize,
        p: usize,
    ) -> Result<ControllerSpec> {
        let mut spec = match self.preset {
            Preset::Auto => ControllerSpec::new(q, mu, dt),
            Preset::Paper => ControllerSpec::paper(q, mu, dt),
        };
        spec.tau = tau;
        let o = &self.observer;
        if let Some(c) = o.coordinates {
            spec.coordinates = c;
        }
        if let Some(rows) = &o.l_gain {
            let name = "gains.observer.L";
            let cols = rows.first().map_or(0, Vec::len);
            if rows.len() != n || rows.iter().any(|r| r.len() != p) {
                return Err(Error::shape(
                    name,
                    format!("({n}, {p})"),
                    format!("({}, {cols})", rows.len()),
                ));
            }
            let l = DMatrix::from_row_iterator(n, p, rows.iter().flatten().copied());
            oism_core::error::check_finite(name, l.as_slice())?;
            spec.l_gain = Some(l);
        }
        if let Some(t) = o.tau {
            if tau.is_some() {
                return Err(Error::value(
                    "tau",
                    "given twice (as tau= and as gains.observer.tau)",
                ));
            }
            if !(t.is_finite() && t > dt) {
                return Err(Error::value(
                    "gains.observer.tau",
                    format!("must be finite and > dt = {dt}, got {t}"),
                ));
            }
            spec.tau = Some(t);
        }
        if let Some(k) = o.filter_order {
            spec.filter_order = k;
        }
        if let Some(b) = o.lag_compensation {
            spec.lag_compensation = b;
        }
        let est = "gains.observer.estimator";
        let margins = |spec: &mut ControllerSpec, margin: Option<f64>, floor: Option<f64>| {
            if let Some(m) = margin {
                spec.m_margin = m;
            }
            if let Some(f) = floor {
                spec.m_floor = f;
            }
        };
        let profiles = |ps: &Profiles, name: &str| -> Result<Vec<Profile>> {
            let v = ps.to_vec();
            if v.is_empty() {
                return Err(Error::value(name, "must not be empty"));
            }
            for (i, p) in v.iter().enumerate() {
                p.validate(&format!("{name}[{i}]"))?;
            }
            Ok(v)
        };
        match &o.estimator {
            None => {}
            Some(Estimator::Auto) => spec.injection = InjectionKind::Auto,
            Some(Estimator::FiniteTime { t_c, noise }) => {
                spec.injection = InjectionKind::FiniteTime;
                if let Some(t) = *t_c {
                    if !(t.is_finite() && t > 0.0) {
                        return Err(Error::value(
                            &format!("{est}.t_c"),
                            format!("must be finite and > 0, got {t}"),
                        ));
                    }
                    spec.t_c = Some(t);
                }
                if let Some(s) = *noise {
                    if !(s.is_finite() && s >= 0.0) {
                        return Err(Error::value(
                            &format!("{est}.noise"),
                            format!("must be finite and >= 0, got {s}"),
                        ));
                    }
                    spec.noise = s;
                }
            }
            Some(Estimator::UnitVector {
                m,
                delta_term,
                margin,
                floor,
            }) => {
                spec.injection = InjectionKind::UnitVector;
                if let Some(m) = m {
                    spec.m_gains = Some(profiles(m, &format!("{est}.M"))?);
                }
                spec.delta_term = delta_term.or(spec.delta_term);
                margins(&mut spec, *margin, *floor);
            }
            Some(Estimator::SuperTwisting {
                alpha,
                lambda,
                delta_term,
                margin,
                floor,
            }) => {
                spec.injection = InjectionKind::SuperTwisting;
                if let Some(a) = alpha {
                    spec.st_alpha = Some(profiles(a, &format!("{est}.alpha"))?);
                }
                if let Some(l) = lambda {
                    spec.st_lambda = Some(profiles(l, &format!("{est}.lambda"))?);
                }
                spec.delta_term = delta_term.or(spec.delta_term);
                margins(&mut spec, *margin, *floor);
            }
            Some(Estimator::Differentiator {
                lipschitz,
                margin,
                floor,
            }) => {
                spec.injection = InjectionKind::Differentiator;
                if let Some(l) = lipschitz {
                    l.0.validate(&format!("{est}.lipschitz"))?;
                    spec.lipschitz = Some(l.0.clone());
                }
                margins(&mut spec, *margin, *floor);
            }
        }
        let s = &self.sliding;
        if let Some(b) = &s.beta {
            b.0.validate("gains.sliding.beta")?;
            spec.beta = Some(b.0.clone());
        }
        if let Some(e) = s.eps_s {
            spec.eps_s = e;
        }
        if let Some(m) = s.margin {
            spec.beta_margin = m;
        }
        if let Some(law) = s.switching {
            if let SwitchingLaw::BoundaryLayer { width } = law {
                if !(width.is_finite() && width >= 0.5) {
                    return Err(Error::value(
                        "gains.sliding.switching.width",
                        format!("the boundary layer's width in units of β·dt must be finite and >= 0.5, got {width}"),
                    ));
                }
            }
            spec.switching = law.into();
        }
        let b = &self.bound;
        if let Some(k) = b.kind {
            spec.bound = k;
        }
        spec.kappa = b.kappa.or(spec.kappa);
        spec.eta = b.eta.or(spec.eta);
        if let Some(tv) = b.time_varying {
            spec.time_varying_gains = tv;
        }
        if let Some(d) = self.divergence_limit {
            if d.is_nan() || d <= 0.0 {
                return Err(Error::value(
                    "gains.divergence_limit",
                    format!("must be > 0, got {d}"),
                ));
            }
            spec.divergence_limit = Some(d);
        }
        Ok(spec)
    }

    /// The options' path of a field the tuning names in its errors (`eps_s`, `observer.tau`,
    /// ...), if these options set it.
    pub fn path_of(&self, field: &str) -> Option<&'static str> {
        let est = self.observer.estimator.as_ref();
        let (path, given) = match field {
            "observer.tau" | "tau" => ("observer.tau", self.observer.tau.is_some()),
            "filter_order" => (
                "observer.filter_order",
                self.observer.filter_order.is_some(),
            ),
            "coordinates" => ("observer.coordinates", self.observer.coordinates.is_some()),
            "l_gain" | "observer.l_gain" => ("observer.L", self.observer.l_gain.is_some()),
            "observer.injection.gains" => (
                "observer.estimator.M",
                matches!(est, Some(Estimator::UnitVector { m: Some(_), .. })),
            ),
            "m_margin" => ("observer.estimator.margin", est.is_some()),
            "m_floor" => ("observer.estimator.floor", est.is_some()),
            "eps_s" => ("sliding.eps_s", self.sliding.eps_s.is_some()),
            "beta_margin" => ("sliding.margin", self.sliding.margin.is_some()),
            "beta" => ("sliding.beta", self.sliding.beta.is_some()),
            "kappa/eta" if self.bound.kappa.is_some() => ("bound.kappa", true),
            "kappa/eta" => ("bound.eta", self.bound.eta.is_some()),
            "kappa" => ("bound.kappa", self.bound.kappa.is_some()),
            "eta" => ("bound.eta", self.bound.eta.is_some()),
            "divergence_limit" => ("divergence_limit", self.divergence_limit.is_some()),
            _ => return None,
        };
        given.then_some(path)
    }

    /// An error of the tuning named as the user gave the value: `gains.<path>` (or the flat
    /// key of `notes`), `tau` if it came from the `tau=` argument.
    pub fn rename(&self, e: Error, notes: &[Deprecation], tau_arg: bool) -> Error {
        let user = |name: &str| -> Option<String> {
            if tau_arg && matches!(name, "observer.tau" | "tau") {
                return Some("tau".into());
            }
            let path = match name.strip_prefix("gains.") {
                Some(p) => p,
                None => self.path_of(name)?,
            };
            Some(match legacy_name(path, notes) {
                Some(old) => format!("gains.{old}"),
                None if notes.is_empty() => format!("gains.{path}"),
                None => {
                    // A flat object: the estimator's own keys carry their estimator's name.
                    let leaf = path.rsplit('.').next().unwrap_or(path);
                    let old = notes
                        .iter()
                        .find(|d| estimator_key(&d.old).is_some_and(|(_, n)| n == leaf))
                        .map(|d| d.old.clone());
                    format!("gains.{}", old.unwrap_or_else(|| path.to_string()))
                }
            })
        };
        match e {
            Error::Value { name, message } => Error::Value {
                name: user(&name).unwrap_or(name),
                message,
            },
            Error::Shape {
                name,
                expected,
                got,
            } => Error::Shape {
                name: user(&name).unwrap_or(name),
                expected,
                got,
            },
            other => other,
        }
    }
}

/// The values a tuning chose, in the shape of [`GainOptions`] (`"observer"`, `"sliding"`,
/// `"bound"`, `"divergence_limit"`; the estimator with only its own parameters), plus
/// `"diagnostics"`: the rest of [`Gains`] (norms, r0, poles, τ's rule, windows, warnings, ...).
pub fn report(gains: &Gains, cfg: &ControllerConfig) -> Value {
    match serde_json::to_value(gains) {
        Ok(Value::Object(flat)) => nest(flat, cfg),
        _ => Value::Null,
    }
}

/// [`report`] from the flat record of `tuning::Gains` (as files of earlier releases hold it);
/// a record already nested is returned as it is.
pub fn nest(mut flat: Map<String, Value>, cfg: &ControllerConfig) -> Value {
    if flat.contains_key("diagnostics") {
        return Value::Object(flat);
    }
    let mut take = |k: &str| flat.remove(k).unwrap_or(Value::Null);
    let kind = take("injection");
    let kind_s = kind.as_str().unwrap_or("").to_string();
    let mut est = Map::new();
    est.insert("kind".into(), kind);
    // The estimator's own fields, from the translation table (the record's field of "M" is "m").
    for (flat_key, m) in FLAT {
        if let Moved::Estimator(owners, name, _) = m {
            if owners.contains(&kind_s.as_str()) {
                let from = if *flat_key == "M" { "m" } else { flat_key };
                est.insert((*name).into(), take(from));
            }
        }
    }
    let mut observer = Map::new();
    observer.insert(
        "coordinates".into(),
        serde_json::to_value(cfg.observer.coordinates).unwrap_or(Value::Null),
    );
    observer.insert("L".into(), take("l_gain"));
    observer.insert("tau".into(), take("tau"));
    observer.insert("filter_order".into(), take("filter_order"));
    observer.insert("lag_compensation".into(), take("lag_compensation"));
    observer.insert("estimator".into(), Value::Object(est));
    let mut sliding = Map::new();
    sliding.insert("beta".into(), take("beta"));
    sliding.insert("eps_s".into(), take("eps_s"));
    sliding.insert("margin".into(), take("beta_margin"));
    sliding.insert(
        "switching".into(),
        serde_json::to_value(SwitchingLaw::from(cfg.switching)).unwrap_or(Value::Null),
    );
    let mut bound = Map::new();
    bound.insert("kind".into(), take("bound"));
    bound.insert("kappa".into(), take("kappa"));
    bound.insert("eta".into(), take("eta"));
    // Not in records of earlier releases: then the constant-gain test of β.
    let tv = flat
        .remove("time_varying_gains")
        .unwrap_or_else(|| Value::from(!matches!(cfg.beta, Profile::Constant(_))));
    bound.insert("time_varying".into(), tv);
    let mut out = Map::new();
    out.insert("observer".into(), Value::Object(observer));
    out.insert("sliding".into(), Value::Object(sliding));
    out.insert("bound".into(), Value::Object(bound));
    out.insert(
        "divergence_limit".into(),
        serde_json::to_value(cfg.divergence_limit).unwrap_or(Value::Null),
    );
    out.insert("diagnostics".into(), Value::Object(flat));
    Value::Object(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn profile_forms() {
        assert_eq!(profile(&json!(4.0), "b").unwrap(), Profile::Constant(4.0));
        assert_eq!(
            profile(&json!({"c1": 2.0, "rate": 0.5}), "b").unwrap(),
            Profile::Exp {
                c0: 0.0,
                c1: 2.0,
                rate: 0.5
            }
        );
        let t = profile(&json!({"h": 0.5, "values": [3.0, 2.0]}), "b").unwrap();
        assert_eq!(t.eval(0.25), 2.5);
        // The tagged form a report shows, with or without width/t0.
        let back = profile(&json!({"table": {"h": 0.5, "values": [3.0, 2.0]}}), "b").unwrap();
        assert_eq!(back, t);
        assert_eq!(
            profile(&json!({"constant": 1.5}), "b").unwrap(),
            Profile::Constant(1.5)
        );
        for bad in [
            json!(-1.0),
            json!("x"),
            json!({"values": [1.0, 2.0]}),
            json!({"h": 1.0, "values": [1.0], "x": 1}),
            json!({"c1": 1.0}),
            json!({"exp": {"c0": 1.0}}),
        ] {
            match profile(&bad, "gains.beta") {
                Err(Error::Value { name, .. }) => assert_eq!(name, "gains.beta", "{bad}"),
                other => panic!("{bad}: {other:?}"),
            }
        }
    }

    fn spec(v: Value) -> Result<ControllerSpec> {
        let (o, _) = GainOptions::from_value(&v)?;
        o.spec(Bound::Constant(1.0), 2.0, 1e-3, None, 2, 1)
    }

    #[test]
    fn nested_options_set_the_spec() {
        let s = spec(json!({
            "observer": {"tau": 0.01, "estimator": {"kind": "unit_vector", "M": [1.0, 2.0], "margin": 0.3}},
            "sliding": {"beta": {"c1": 2.0, "rate": 1.0}, "switching": {"law": "unit"}},
            "bound": {"kind": "lyapunov", "time_varying": false},
        }))
        .unwrap();
        assert_eq!(s.tau, Some(0.01));
        assert_eq!(s.injection, InjectionKind::UnitVector);
        assert_eq!(s.m_gains.as_ref().map(Vec::len), Some(2));
        assert_eq!(s.m_margin, 0.3);
        assert_eq!(s.switching, Switching::Unit);
        assert_eq!(s.bound, BoundKind::Lyapunov);
        assert!(!s.time_varying_gains);
        let s = spec(json!({"sliding": {"switching": {"law": "boundary_layer"}}})).unwrap();
        assert_eq!(s.switching, Switching::BoundaryLayer { width: 1.0 });
    }

    #[test]
    fn unknown_keys_and_foreign_parameters_are_refused_by_their_field() {
        for (bad, name) in [
            (json!({"observer": {"tauu": 1.0}}), "gains.observer.tauu"),
            (
                json!({"observer": {"estimator": {"kind": "finite_time", "M": 1.0}}}),
                "gains.observer.estimator.M",
            ),
            (json!({"sliding": {"beta": "x"}}), "gains.sliding.beta"),
            (json!({"bound": {"kind": "tight"}}), "gains.bound.kind"),
            (json!({"nope": 1}), "gains"),
            (json!({"observer": {"tau": 1e-4}}), "gains.observer.tau"),
            (
                json!({"sliding": {"switching": {"law": "boundary_layer", "width": 0.1}}}),
                "gains.sliding.switching.width",
            ),
            (json!({"observer": {"L": [[1.0]]}}), "gains.observer.L"),
        ] {
            match spec(bad.clone()) {
                Err(Error::Value { name: n, .. }) | Err(Error::Shape { name: n, .. }) => {
                    assert_eq!(n, name, "{bad}")
                }
                other => panic!("{bad}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_bad_type_or_choice_is_named_by_its_field_and_says_what_is_wrong() {
        for (bad, name, says) in [
            (
                json!({"observer": {"tau": "x"}}),
                "gains.observer.tau",
                "invalid type: string \"x\", expected f64",
            ),
            (
                json!({"observer": {"filter_order": -1}}),
                "gains.observer.filter_order",
                "invalid value",
            ),
            (
                json!({"observer": {"coordinates": "polar"}}),
                "gains.observer.coordinates",
                "unknown variant `polar`",
            ),
            (
                json!({"observer": {"L": [[1.0, "a"]]}}),
                "gains.observer.L[0][1]",
                "invalid type",
            ),
            (
                json!({"observer": {"estimator": {"kind": "unit_vector", "margin": "big"}}}),
                "gains.observer.estimator.margin",
                "invalid type",
            ),
            (
                json!({"observer": {"estimator": {"kind": "unit_vector", "M": [1.0, "x"]}}}),
                "gains.observer.estimator.M",
                "must be a number, {\"c0\"",
            ),
            (
                json!({"observer": {"estimator": {"kind": "magic"}}}),
                "gains.observer.estimator.kind",
                "unknown variant `magic`",
            ),
            (
                json!({"observer": {"estimator": {"t_c": 1.0}}}),
                "gains.observer.estimator",
                "missing field `kind`",
            ),
            (
                json!({"sliding": {"switching": {"law": "unit", "width": 1.0}}}),
                "gains.sliding.switching.width",
                "unknown field `width`",
            ),
            (
                json!({"sliding": {"eps_s": true}}),
                "gains.sliding.eps_s",
                "invalid type: boolean",
            ),
            (
                json!({"bound": {"time_varying": 1}}),
                "gains.bound.time_varying",
                "expected a boolean",
            ),
            (
                json!({"preset": "fast"}),
                "gains.preset",
                "unknown variant `fast`",
            ),
            (
                json!({"divergence_limit": "x"}),
                "gains.divergence_limit",
                "invalid type",
            ),
        ] {
            match GainOptions::from_value(&bad) {
                Err(Error::Value { name: n, message }) => {
                    assert_eq!(n, name, "{bad}");
                    assert!(message.contains(says), "{bad}: {message}");
                }
                other => panic!("{bad}: {other:?}"),
            }
        }
    }

    #[test]
    fn the_flat_keys_translate_with_a_note_each() {
        let (o, notes) = GainOptions::from_value(&json!({
            "tau": 0.01, "M": 5.0, "injection": "unit_vector", "u1": "unit", "beta_margin": 0.3,
            "t_c": 0.1, "bound": "lyapunov"
        }))
        .unwrap();
        assert_eq!(o.observer.tau, Some(0.01));
        assert!(matches!(
            o.observer.estimator,
            Some(Estimator::UnitVector { m: Some(_), .. })
        ));
        assert_eq!(o.sliding.switching, Some(SwitchingLaw::Unit {}));
        assert_eq!(o.sliding.margin, Some(0.3));
        assert_eq!(o.bound.kind, Some(BoundKind::Lyapunov));
        let new = |k: &str| notes.iter().find(|d| d.old == k).map(|d| d.new.clone());
        assert_eq!(new("tau"), Some(Some("observer.tau".into())));
        assert_eq!(new("t_c"), Some(None), "t_c has no effect with unit_vector");
        // Without "injection" the estimator is the one auto resolves to.
        let (o, _) = GainOptions::from_value(&json!({"noise": 1e-3})).unwrap();
        assert!(matches!(
            o.observer.estimator,
            Some(Estimator::FiniteTime { noise: Some(_), .. })
        ));
        let (o, _) = GainOptions::from_value(&json!({"preset": "paper", "M": 2.0})).unwrap();
        assert!(matches!(
            o.observer.estimator,
            Some(Estimator::UnitVector { .. })
        ));
        // Errors keep the flat names.
        for (bad, name) in [
            (json!({"tau": -1.0}), "gains.tau"),
            (json!({"u1": "unit", "u1_width": 2.0}), "gains.u1_width"),
            (json!({"injection": "foo"}), "gains.injection"),
            (json!({"M": "x"}), "gains.M"),
        ] {
            let r = GainOptions::from_value(&bad)
                .and_then(|(o, n)| {
                    o.spec(Bound::Constant(1.0), 2.0, 1e-3, None, 2, 1)
                        .map_err(|e| o.rename(e, &n, false))
                })
                .map(|_| ());
            match r {
                Err(Error::Value { name: n, .. }) => assert_eq!(n, name, "{bad}"),
                other => panic!("{bad}: {other:?}"),
            }
        }
    }
}
