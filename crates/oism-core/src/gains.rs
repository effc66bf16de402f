//! Time profiles of the loop gains: β(t) of the OISM (paper eq. (14), docs/method.md §2) and the observer
//! injection gains M_k(t) (paper eq. (36), docs/method.md §3).
//!
//! The paper takes constant gains. Its conditions, though, are bounds that decay with the bound
//! `|r(t)| ≤ κ e^{−ηt} r_0` on the Luenberger error, so [`Profile::Exp`] lets a gain follow that
//! decay (`c0 + c1·e^{−rate·t}`), and [`Profile::Table`] takes any tabulated shape (for example
//! `q(t)` given as a table). Evaluation is allocation-free.
use crate::error::{Error, Result};
use crate::schedule::Table;

/// A non-negative scalar gain as a function of time.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Profile {
    /// The same value at every t (the paper's choice).
    Constant(f64),
    /// `c0 + c1·exp(−rate·t)`, with `c0 ≥ 0`, `c0 + c1 ≥ 0`, `rate ≥ 0`.
    Exp {
        /// Value as t → ∞.
        c0: f64,
        /// Extra value at t = 0.
        c1: f64,
        /// Decay rate (1/s).
        rate: f64,
    },
    /// A one-column table, interpolated linearly and clamped outside its grid.
    Table(Table),
}

impl Profile {
    /// Value at `t`.
    #[inline]
    pub fn eval(&self, t: f64) -> f64 {
        match self {
            Profile::Constant(c) => *c,
            Profile::Exp { c0, c1, rate } => c0 + c1 * crate::num::exp(-rate * t),
            Profile::Table(tab) => tab.eval1(t),
        }
    }

    /// The largest value over `t ≥ 0` (exact for the constant and exponential shapes, the largest
    /// table entry otherwise).
    pub fn max(&self) -> f64 {
        match self {
            Profile::Constant(c) => *c,
            Profile::Exp { c0, c1, .. } => c0 + c1.max(0.0),
            Profile::Table(tab) => tab.values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    /// Checks the profile is finite and non-negative at every t.
    pub fn validate(&self, name: &str) -> Result<()> {
        match self {
            Profile::Constant(c) => {
                if !(c.is_finite() && *c >= 0.0) {
                    return Err(Error::value(
                        name,
                        alloc::format!("constant gain {c} must be finite and >= 0"),
                    ));
                }
            }
            Profile::Exp { c0, c1, rate } => {
                if !(c0.is_finite() && c1.is_finite() && rate.is_finite()) {
                    return Err(Error::value(name, "c0, c1 and rate must be finite"));
                }
                if *c0 < 0.0 || c0 + c1 < 0.0 || *rate < 0.0 {
                    return Err(Error::value(
                        name,
                        alloc::format!("need c0 >= 0, c0 + c1 >= 0, rate >= 0 (got c0 = {c0}, c1 = {c1}, rate = {rate})"),
                    ));
                }
            }
            Profile::Table(tab) => {
                if tab.width != 1 {
                    return Err(Error::shape(
                        name,
                        "a table of width 1",
                        alloc::format!("width {}", tab.width),
                    ));
                }
                let tab2 = Table::new(tab.t0, tab.h, tab.width, tab.values.clone())?;
                if let Some(v) = tab2.values.iter().find(|v| **v < 0.0) {
                    return Err(Error::value(
                        name,
                        alloc::format!("table entry {v} must be >= 0"),
                    ));
                }
            }
        }
        Ok(())
    }
}

impl From<f64> for Profile {
    fn from(c: f64) -> Self {
        Profile::Constant(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn shapes() {
        assert_eq!(Profile::Constant(2.0).eval(3.0), 2.0);
        let e = Profile::Exp {
            c0: 1.0,
            c1: 2.0,
            rate: 0.5,
        };
        assert!((e.eval(0.0) - 3.0).abs() < 1e-15);
        assert!((e.eval(2.0) - (1.0 + 2.0 * (-1.0f64).exp())).abs() < 1e-15);
        assert_eq!(e.max(), 3.0);
        let t = Profile::Table(Table::new(0.0, 1.0, 1, alloc::vec![1.0, 3.0]).unwrap());
        assert_eq!(t.eval(0.5), 2.0);
        assert!(Profile::Constant(-1.0).validate("g").is_err());
        assert!(Profile::Exp {
            c0: 1.0,
            c1: -2.0,
            rate: 1.0
        }
        .validate("g")
        .is_err());
        assert!(Profile::Constant(f64::NAN).validate("g").is_err());
        assert!(e.validate("g").is_ok());
    }
}
