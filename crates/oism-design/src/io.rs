//! Saving and loading a controller as JSON.
//!
//! The format (`"format": "oism-controller"`, `"version": 1`) is one JSON object:
//!
//! ```text
//! {
//!   "format": "oism-controller",
//!   "version": 1,
//!   "controller": {                       // oism_core::ControllerConfig
//!     "plants": [ {"a": [[..],..], "b": [[..],..], "c": [[..],..]}, ... ],   // matrices as rows
//!     "dt": 1e-4,
//!     "horizon": 5.0,
//!     "schedule": {"t0": 0, "h": 0.01, "width": m*(n̄+1), "values": [...]},  // rows K(t) row-major, then k(t)
//!                 // + optional "slopes": [...] (d/dt of values: cubic Hermite; absent: linear)
//!     "d":        {"t0": 0, "h": 1, "width": n̄, "values": [...]},
//!     "beta": {"exp": {"c0": .., "c1": .., "rate": ..}}  |  {"constant": 4.0}  |  {"table": {..}},
//!     "observer": {
//!       "l_gain": [[..],..],                                  // n̄ × p̄
//!       "tau": 0.01, "filter_order": 2,
//!       "injection": {"unit_vector": {"gains": [profile, ...]}}
//!                  | {"super_twisting": {"alpha": [profile, ...], "lambda": [profile, ...]}},
//!       "coordinates": "sliding_compensated" | "paper"
//!     },
//!     "switching": "unit" | {"boundary_layer": {"width": 1.0}},  // optional (absent: "unit")
//!     "divergence_limit": 1e12                                 // optional
//!   },
//!   "costs": {"q": [..], "g": [..], "r": [[..]], "designed": [..], "designed_value": ..} | null,
//!   "x0": [...] | null,            // the nominal initial state of the design
//!   "q_bound": 1.0 | null,          // the bound on |γ| the gains were tuned for
//!   "gains": {...} | null           // tuning::Gains, for information only (ignored on load)
//! }
//! ```
//!
//! Loading checks the format name and version and rebuilds (and so re-validates) the controller.
use crate::simulate::CostWeights;
use crate::tuning::Gains;
use oism_core::{Controller, ControllerConfig, Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format name.
pub const FORMAT: &str = "oism-controller";
/// The format version.
pub const VERSION: u32 = 1;

/// A saved controller with what is needed to run and judge it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SavedController {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// The controller.
    pub controller: ControllerConfig,
    /// LQ weights and designed costs.
    #[serde(default)]
    pub costs: Option<CostWeights>,
    /// Nominal initial state.
    #[serde(default)]
    pub x0: Option<Vec<f64>>,
    /// The bound q on |γ| used by the tuning.
    #[serde(default)]
    pub q_bound: Option<f64>,
    /// The tuning record (written, not read back).
    #[serde(default, skip_deserializing)]
    pub gains: Option<serde_json::Value>,
}

impl SavedController {
    /// Wraps a controller.
    pub fn new(
        ctrl: &Controller,
        costs: Option<CostWeights>,
        x0: Option<Vec<f64>>,
        q_bound: Option<f64>,
        gains: Option<&Gains>,
    ) -> Self {
        SavedController {
            format: FORMAT.into(),
            version: VERSION,
            controller: ctrl.config().clone(),
            costs,
            x0,
            q_bound,
            gains: gains.and_then(|g| serde_json::to_value(g).ok()),
        }
    }
    /// Rebuilds the controller (validating it).
    pub fn build(&self) -> Result<Controller> {
        Controller::new(self.controller.clone())
    }
    /// As a JSON string.
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string_pretty(self)
            .map_err(|e| Error::value("controller", format!("cannot serialise: {e}")))
    }
    /// From a JSON string.
    pub fn from_json(s: &str) -> Result<Self> {
        let v: SavedController = serde_json::from_str(s)
            .map_err(|e| Error::value("json", format!("not an oism controller: {e}")))?;
        if v.format != FORMAT {
            return Err(Error::value(
                "format",
                format!("expected \"{FORMAT}\", got \"{}\"", v.format),
            ));
        }
        if v.version != VERSION {
            return Err(Error::value(
                "version",
                format!("expected {VERSION}, got {}", v.version),
            ));
        }
        Ok(v)
    }
}

/// Writes a saved controller to a file.
pub fn save(path: impl AsRef<Path>, saved: &SavedController) -> Result<()> {
    let p = path.as_ref();
    std::fs::write(p, saved.to_json()?)
        .map_err(|e| Error::value("path", format!("cannot write {}: {e}", p.display())))
}

/// Reads a saved controller from a file.
pub fn load(path: impl AsRef<Path>) -> Result<SavedController> {
    let p = path.as_ref();
    let s = std::fs::read_to_string(p)
        .map_err(|e| Error::value("path", format!("cannot read {}: {e}", p.display())))?;
    SavedController::from_json(&s)
}
