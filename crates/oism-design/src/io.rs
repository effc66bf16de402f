//! Saving and loading a controller as JSON.
//!
//! The format (`"format": "oism-controller"`, `"version": 2`) is one JSON object:
//!
//! ```text
//! {
//!   "format": "oism-controller",
//!   "version": 2,
//!   "checksum": "fnv1a64:0123456789abcdef",  // over the rest of the document, see below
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
//!   "mu": 2.0 | null,               // the bound μ on |x_a(0)| the gains were tuned for (optional)
//!   "x_tilde0": [...] | null,       // the observer's initial estimate (optional; null: zero)
//!   "gains": {...} | null           // tuning::options::report, for information (not rebuilt)
//! }
//! ```
//!
//! Loading checks the format name and version, the checksum, the shapes of `costs` against the
//! plants (`costs.q[a]`, `costs.g[a]` n_a×n_a, `costs.r` m×m, `costs.designed` one per plant,
//! all finite) and rebuilds (and so re-validates) the controller.
//!
//! **Checksum** (version 2): `"fnv1a64:"` and 16 hex digits, the 64-bit FNV-1a hash of the
//! canonical form of the document without its `"checksum"` key: compact JSON, object keys
//! sorted, numbers as serde_json writes them (the shortest text that reads back to the same
//! f64). Whitespace, key order and number spelling (`1e-4` or `0.0001`) do not change it, so a
//! document re-formatted by another JSON tool still loads; a changed value does (any one changed
//! byte always changes an FNV-1a hash). A mismatch is an error named `checksum`. A version-2
//! document without a checksum is refused; version-1 documents (written before checksums)
//! load unchecked. To edit a file by hand, load it, change it in code and save it again — or
//! remove `"checksum"` and set `"version": 1`.
//!
//! **Files** are read by [`read_text`]: regular files only (a FIFO, a device such as
//! `/dev/zero` or a directory is refused before it is opened) of at most [`MAX_FILE_BYTES`].
//! [`save`] writes atomically (a temporary file in the same folder, then a rename) and refuses
//! a document over the cap, so that whatever it writes can be read back.
use crate::simulate::CostWeights;
use crate::tuning::{ControllerSpec, Gains};
use crate::MinMaxDesign;
use oism_core::{Controller, ControllerConfig, Error, Result};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::io::Read;
use std::path::Path;

/// The format name.
pub const FORMAT: &str = "oism-controller";
/// The format version written (2: with a checksum). Versions 1..=VERSION are read.
pub const VERSION: u32 = 2;
/// The key of the checksum.
pub const CHECKSUM_KEY: &str = "checksum";
/// The largest file oism reads (controller documents, `oism run` configurations, sweep
/// checkpoint parts): 256 MiB. A file over it is refused before it is read.
pub const MAX_FILE_BYTES: u64 = 256 << 20;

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
    /// The bound μ the gains were tuned for.
    #[serde(default)]
    pub mu: Option<f64>,
    /// The observer's initial estimate x̃(0) (None: zero).
    #[serde(default)]
    pub x_tilde0: Option<Vec<f64>>,
    /// The tuning record ([`crate::tuning::options::report`]; records of earlier releases are
    /// flat `tuning::Gains`). Read back for information only: nothing is rebuilt from it.
    #[serde(default)]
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
            mu: None,
            x_tilde0: None,
            gains: gains.map(|g| crate::tuning::options::report(g, ctrl.config())),
        }
    }
    /// Tunes the controller of `spec` for a min-max design: the document of what it needs (the
    /// design's costs and x(0), q, μ, x̃(0), the tuning's report), the controller and the
    /// tuning's record.
    pub fn tune(des: &MinMaxDesign, spec: &ControllerSpec) -> Result<(Self, Controller, Gains)> {
        let (ctrl, gains) = spec.from_design(des)?;
        let mut saved = Self::new(
            &ctrl,
            Some(CostWeights::from_system(&des.system, Some(des))),
            Some(des.x0.as_slice().to_vec()),
            Some(spec.q.max()),
            Some(&gains),
        );
        saved.mu = Some(spec.mu);
        saved.x_tilde0 = spec.x_tilde0.as_ref().map(|v| v.as_slice().to_vec());
        Ok((saved, ctrl, gains))
    }
    /// Rebuilds the controller (validating it).
    pub fn build(&self) -> Result<Controller> {
        Controller::new(self.controller.clone())
    }
    /// As a JSON string (with its checksum).
    pub fn to_json(&self) -> Result<String> {
        let mut v = serde_json::to_value(self)
            .map_err(|e| Error::value("controller", format!("cannot serialise: {e}")))?;
        seal(&mut v);
        serde_json::to_string_pretty(&v)
            .map_err(|e| Error::value("controller", format!("cannot serialise: {e}")))
    }
    /// From a JSON string: the format, version and checksum are checked first, then the fields
    /// (see the module documentation).
    pub fn from_json(s: &str) -> Result<Self> {
        let doc: Value = serde_json::from_str(s)
            .map_err(|e| Error::value("json", format!("not an oism controller: {e}")))?;
        check_header(&doc)?;
        let v: SavedController = serde_json::from_value(doc)
            .map_err(|e| Error::value("json", format!("not an oism controller: {e}")))?;
        v.check_costs()?;
        v.check_states()?;
        Ok(v)
    }
    /// `x0` and `x_tilde0` have one entry per state of the stack, all finite.
    fn check_states(&self) -> Result<()> {
        let n: usize = self.controller.plants.iter().map(|p| p.a.nrows()).sum();
        for (name, x) in [("x0", &self.x0), ("x_tilde0", &self.x_tilde0)] {
            if let Some(x) = x {
                if x.len() != n {
                    return Err(Error::shape(
                        name,
                        format!("({n},)"),
                        format!("({},)", x.len()),
                    ));
                }
                finite_all(x, name)?;
            }
        }
        Ok(())
    }
    /// `costs` agrees with the plants: `q[a]`, `g[a]` n_a×n_a, `r` m×m, one `designed` cost
    /// per plant, all finite.
    fn check_costs(&self) -> Result<()> {
        let Some(c) = &self.costs else {
            return Ok(());
        };
        let plants = &self.controller.plants;
        let big_n = plants.len();
        for (key, list) in [("costs.q", &c.q), ("costs.g", &c.g)] {
            if list.len() != big_n {
                return Err(Error::shape(
                    key,
                    format!("{big_n} matrices (one per plant)"),
                    format!("{} matrices", list.len()),
                ));
            }
            for (a, (w, p)) in list.iter().zip(plants).enumerate() {
                let n = p.a.nrows();
                if w.shape() != (n, n) {
                    let (r, k) = w.shape();
                    return Err(Error::shape(
                        &format!("{key}[{a}]"),
                        format!("{n}x{n}"),
                        format!("{r}x{k}"),
                    ));
                }
                finite_all(w.as_slice(), &format!("{key}[{a}]"))?;
            }
        }
        let m = plants.first().map_or(0, |p| p.b.ncols());
        if c.r.shape() != (m, m) {
            let (r, k) = c.r.shape();
            return Err(Error::shape(
                "costs.r",
                format!("{m}x{m}"),
                format!("{r}x{k}"),
            ));
        }
        finite_all(c.r.as_slice(), "costs.r")?;
        if let Some(d) = &c.designed {
            if d.len() != big_n {
                return Err(Error::shape(
                    "costs.designed",
                    format!("({big_n},) (one cost per plant)"),
                    format!("({},)", d.len()),
                ));
            }
            finite_all(d, "costs.designed")?;
        }
        if let Some(v) = c.designed_value {
            finite_all(&[v], "costs.designed_value")?;
        }
        Ok(())
    }
}

fn finite_all(xs: &[f64], name: &str) -> Result<()> {
    match xs.iter().find(|x| !x.is_finite()) {
        Some(x) => Err(Error::value(name, format!("must be finite, got {x}"))),
        None => Ok(()),
    }
}

/// Checks the format name, the version and (from version 2 on) the checksum of a parsed
/// controller document.
pub fn check_header(doc: &Value) -> Result<()> {
    let Some(obj) = doc.as_object() else {
        return Err(Error::value(
            "json",
            "not an oism controller: expected a JSON object",
        ));
    };
    match obj.get("format") {
        Some(Value::String(f)) if f == FORMAT => {}
        Some(Value::String(f)) => {
            return Err(Error::value(
                "format",
                format!("expected \"{FORMAT}\", got \"{f}\""),
            ))
        }
        Some(other) => {
            return Err(Error::value(
                "format",
                format!("expected \"{FORMAT}\", got {other}"),
            ))
        }
        None => {
            return Err(Error::value(
                "format",
                "is missing (not an oism controller)",
            ))
        }
    }
    let version = match obj.get("version").map(Value::as_u64) {
        Some(Some(v)) if (1..=u64::from(VERSION)).contains(&v) => v,
        Some(_) => {
            return Err(Error::value(
                "version",
                format!(
                    "expected 1 to {VERSION}, got {}",
                    obj.get("version").unwrap_or(&Value::Null)
                ),
            ))
        }
        None => return Err(Error::value("version", "is missing")),
    };
    match obj.get(CHECKSUM_KEY) {
        None if version >= 2 => Err(Error::value(
            CHECKSUM_KEY,
            format!("is missing (a version-{version} document always has one)"),
        )),
        None => Ok(()),
        Some(Value::String(got)) => {
            let want = checksum(doc);
            if *got == want {
                Ok(())
            } else {
                Err(Error::value(
                    CHECKSUM_KEY,
                    format!(
                        "mismatch: the document says {got}, its content hashes to {want}; it was \
                         changed or damaged after it was written"
                    ),
                ))
            }
        }
        Some(other) => Err(Error::value(
            CHECKSUM_KEY,
            format!("must be a string \"fnv1a64:<16 hex digits>\", got {other}"),
        )),
    }
}

/// The checksum of a document (its `"checksum"` key left out): `"fnv1a64:"` and 16 hex digits
/// (see the module documentation).
pub fn checksum(doc: &Value) -> String {
    let mut text = String::new();
    canonical(doc, true, &mut text);
    format!("fnv1a64:{:016x}", fnv1a64(text.as_bytes()))
}

/// Sets (or replaces) the `"checksum"` key of a document object.
pub fn seal(doc: &mut Value) {
    let sum = checksum(doc);
    if let Value::Object(o) = doc {
        o.insert(CHECKSUM_KEY.into(), Value::String(sum));
    }
}

/// The 64-bit FNV-1a hash.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Compact JSON with sorted keys (`top`: the checksum key of the outer object left out).
fn canonical(v: &Value, top: bool, out: &mut String) {
    match v {
        Value::Object(o) => {
            let mut keys: Vec<&String> = o
                .keys()
                .filter(|k| !(top && k.as_str() == CHECKSUM_KEY))
                .collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(k.clone()).to_string());
                out.push(':');
                canonical(&o[k], false, out);
            }
            out.push('}');
        }
        Value::Array(a) => {
            out.push('[');
            for (i, x) in a.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                canonical(x, false, out);
            }
            out.push(']');
        }
        other => out.push_str(&other.to_string()),
    }
}

/// Reads a text file of at most [`MAX_FILE_BYTES`]: regular files only, checked before the
/// file is opened (a FIFO would block, `/dev/zero` never ends) and again on the open handle.
/// Every failure is an error named `path` whose message starts "cannot read `<path>`".
pub fn read_text(path: impl AsRef<Path>) -> Result<String> {
    let p = path.as_ref();
    let fail = |why: String| Error::value("path", format!("cannot read {}: {why}", p.display()));
    let regular = |md: &std::fs::Metadata| -> Result<()> {
        if !md.is_file() {
            return Err(fail(format!(
                "not a regular file (a {}); oism reads regular files only",
                kind(md)
            )));
        }
        if md.len() > MAX_FILE_BYTES {
            return Err(fail(format!(
                "{} bytes, over the {MAX_FILE_BYTES}-byte cap (MAX_FILE_BYTES)",
                md.len()
            )));
        }
        Ok(())
    };
    regular(&std::fs::metadata(p).map_err(|e| fail(e.to_string()))?)?;
    let f = std::fs::File::open(p).map_err(|e| fail(e.to_string()))?;
    regular(&f.metadata().map_err(|e| fail(e.to_string()))?)?;
    // The size may grow after the stat (or be 0 for /proc files): read one byte past the cap.
    let mut bytes = Vec::new();
    f.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(e.to_string()))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(fail(format!(
            "over the {MAX_FILE_BYTES}-byte cap (MAX_FILE_BYTES)"
        )));
    }
    String::from_utf8(bytes).map_err(|_| fail("stream did not contain valid UTF-8".into()))
}

fn kind(md: &std::fs::Metadata) -> &'static str {
    let t = md.file_type();
    if t.is_dir() {
        return "directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "FIFO";
        }
        if t.is_char_device() || t.is_block_device() {
            return "device";
        }
        if t.is_socket() {
            return "socket";
        }
    }
    "special file"
}

/// Writes a text file atomically (a temporary file beside it, flushed, then renamed over it),
/// refusing text over [`MAX_FILE_BYTES`] (it could not be read back). Failures are errors named
/// `path` whose message starts "cannot write `<path>`".
pub fn write_text(path: impl AsRef<Path>, text: &str) -> Result<()> {
    use std::io::Write;
    let p = path.as_ref();
    let fail = |why: String| Error::value("path", format!("cannot write {}: {why}", p.display()));
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(fail(format!(
            "the document is {} bytes, over the {MAX_FILE_BYTES}-byte cap (MAX_FILE_BYTES) of \
             what oism reads back",
            text.len()
        )));
    }
    if p.is_dir() {
        return Err(fail("is a directory".into()));
    }
    let name = p
        .file_name()
        .ok_or_else(|| fail("not a file name".into()))?
        .to_string_lossy();
    // Unique per process and call (two threads saving the same path do not share one).
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = p.with_file_name(format!(".{name}.tmp{}-{k}", std::process::id()));
    let written = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, p)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(fail(e.to_string()));
    }
    Ok(())
}

/// `MinMaxDesign.save` (Python) and the like: the controller of the default tuning
/// ([`ControllerSpec::new`]) for dt, a constant bound q ≥ |γ| and μ, written to `path`.
pub fn save_tuned(
    path: impl AsRef<Path>,
    des: &MinMaxDesign,
    dt: f64,
    q: f64,
    mu: f64,
) -> Result<()> {
    if !(q.is_finite() && q >= 0.0) {
        return Err(Error::value(
            "q",
            format!("must be finite and >= 0, got {q}"),
        ));
    }
    if !(mu.is_finite() && mu > 0.0) {
        return Err(Error::value(
            "mu",
            format!("must be finite and > 0, got {mu}"),
        ));
    }
    let spec = ControllerSpec::new(crate::tuning::Bound::Constant(q), mu, dt);
    let (saved, _, _) = SavedController::tune(des, &spec)?;
    save(path, &saved)
}

/// Writes a saved controller to a file (atomically, see [`write_text`]).
pub fn save(path: impl AsRef<Path>, saved: &SavedController) -> Result<()> {
    write_text(path, &saved.to_json()?)
}

/// Reads a saved controller from a file (see [`read_text`] and
/// [`SavedController::from_json`]); the errors of the document carry the file's path.
pub fn load(path: impl AsRef<Path>) -> Result<SavedController> {
    let p = path.as_ref();
    let s = read_text(p)?;
    SavedController::from_json(&s).map_err(|e| in_file(e, &p.display().to_string()))
}

/// An error about a document, with the file it came from in its message.
pub fn in_file(e: Error, path: &str) -> Error {
    match e {
        Error::Value { name, message } => Error::Value {
            name,
            message: format!("{message} (in {path})"),
        },
        Error::Shape {
            name,
            expected,
            got,
        } => Error::Shape {
            name,
            expected: format!("{expected} (in {path})"),
            got,
        },
        Error::Assumption {
            assumption,
            message,
        } => Error::Assumption {
            assumption,
            message: format!("{message} (in {path})"),
        },
        Error::Design { message } => Error::Design {
            message: format!("{message} (in {path})"),
        },
        other => other,
    }
}
