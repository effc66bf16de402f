//! `Controller.export`: conversion only — the exporter is `oism_design::export`.
use crate::control::PyController;
use crate::errors::{detached, to_py};
use oism_core::Error;
use oism_design::export::{export, DesignNotes, ExportOptions, Precision};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// `f32=`: a bool.
pub fn f32_flag(obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    crate::args::boolean(obj, "f32")
}

/// `max_bytes=`: an int or None.
pub fn max_bytes(obj: &Bound<'_, PyAny>) -> PyResult<Option<i64>> {
    crate::args::opt_int(obj, "max_bytes")
}

/// Exports `c` (see `PyController::export`) and returns the report as a dict.
pub fn run<'py>(
    py: Python<'py>,
    c: &PyController,
    rust: Option<PathBuf>,
    cdir: Option<PathBuf>,
    f32: bool,
    max_bytes: Option<i64>,
) -> PyResult<Bound<'py, PyDict>> {
    let max_bytes = match max_bytes {
        None => None,
        Some(b) if b > 0 => Some(b as usize),
        Some(b) => {
            return Err(to_py(Error::value(
                "max_bytes",
                format!("a flash budget must be > 0 bytes, got {b}"),
            )))
        }
    };
    let lambda = c
        .design
        .as_ref()
        .map(|d| d.bind(py).get().inner.weights.clone());
    let notes = DesignNotes {
        lambda,
        costs: c.costs.clone(),
        x0: c.x0.clone(),
        x_tilde0: c.x_tilde0.clone(),
        q: c.q_bound,
        mu: c.mu,
    };
    let opts = ExportOptions {
        precision: if f32 { Precision::F32 } else { Precision::F64 },
        max_bytes,
    };
    let ctrl = &c.ctrl;
    let (ex, files) = detached(py, || {
        let ex = export(ctrl, &notes, &opts)?;
        let mut files = vec![];
        if let Some(p) = &rust {
            ex.write_rust(p)?;
            files.push(p.display().to_string());
        }
        if let Some(d) = &cdir {
            ex.write_c(d)?;
            for f in [
                oism_design::export::C_HEADER,
                oism_design::export::C_SOURCE,
                oism_design::export::C_PLANT,
            ] {
                files.push(d.join(f).display().to_string());
            }
        }
        Ok((ex, files))
    })?;
    let out = PyDict::new(py);
    out.set_item(
        "precision",
        match ex.precision {
            Precision::F64 => "f64",
            Precision::F32 => "f32",
        },
    )?;
    let sizes = PyDict::new(py);
    for s in &ex.sizes {
        sizes.set_item(&s.name, s.bytes)?;
    }
    out.set_item("sizes", sizes)?;
    out.set_item("total_bytes", ex.total_bytes)?;
    out.set_item("state_len", ex.state_len)?;
    out.set_item("files", files)?;
    out.set_item("report", ex.report())?;
    match &ex.coarsening {
        None => out.set_item("coarsening", py.None())?,
        Some(k) => {
            let d = PyDict::new(py);
            d.set_item("max_bytes", k.max_bytes)?;
            d.set_item("full_bytes", k.full_bytes)?;
            let rows = PyDict::new(py);
            for (name, a, b) in &k.rows {
                rows.set_item(name, (a, b))?;
            }
            d.set_item("rows", rows)?;
            match &k.accuracy {
                None => d.set_item("accuracy", py.None())?,
                Some(a) => {
                    let acc = PyDict::new(py);
                    acc.set_item("full_worst_cost", a.full_worst_cost)?;
                    acc.set_item("coarse_worst_cost", a.coarse_worst_cost)?;
                    acc.set_item("full_error", a.full_error)?;
                    acc.set_item("coarse_error", a.coarse_error)?;
                    acc.set_item("max_du", a.max_du)?;
                    acc.set_item("t_c", a.t_c)?;
                    acc.set_item("diverged", a.diverged)?;
                    d.set_item("accuracy", acc)?;
                }
            }
            out.set_item("coarsening", d)?;
        }
    }
    match &ex.precision_check {
        None => out.set_item("precision_check", py.None())?,
        Some(c) => {
            let d = PyDict::new(py);
            d.set_item("error_f32", c.error_f32)?;
            d.set_item("error_f64", c.error_f64)?;
            d.set_item("worst_cost_f32", c.worst_cost_f32)?;
            d.set_item("worst_cost_f64", c.worst_cost_f64)?;
            d.set_item("fallback_f32", c.fallback_f32)?;
            d.set_item("fallback_f64", c.fallback_f64)?;
            d.set_item("diverged_f32", c.diverged_f32)?;
            out.set_item("precision_check", d)?;
        }
    }
    out.set_item("warnings", ex.warnings.clone())?;
    if !ex.warnings.is_empty() {
        let cls = py
            .import(crate::errors::ERRORS_MODULE)?
            .getattr("OismWarning")?;
        for w in &ex.warnings {
            let msg = std::ffi::CString::new(w.replace('\0', " ")).unwrap_or_default();
            PyErr::warn(py, &cls, &msg, 1)?;
        }
    }
    Ok(out)
}
