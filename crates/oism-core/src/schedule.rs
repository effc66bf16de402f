//! Tables on a uniform time grid: the gain schedule `K(t), k(t)` and the known input `d(t)`. A
//! uniform grid makes a lookup O(1), which the loop needs.
//!
//! Without slopes a table is interpolated linearly (error O(h²)). With the derivative at every
//! node (`slopes`, for the gain schedule the right-hand sides of the Riccati and shift equations)
//! it is interpolated by cubic Hermite, error O(h⁴): on the paper's example 10⁴× smaller off-grid
//! at the design grid (docs/schedule.md).
use crate::embedded::tables;
use crate::error::{Error, Result};
use alloc::vec::Vec;

/// Rows of `width` numbers at `t0 + i*h`, `i = 0..rows`. One row means a constant.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Table {
    /// First grid time.
    pub t0: f64,
    /// Grid step (ignored with one row).
    pub h: f64,
    /// Numbers per row.
    pub width: usize,
    /// Row-major values, `rows * width` long.
    pub values: Vec<f64>,
    /// d/dt of `values` at the nodes, the same layout (empty: linear interpolation). Optional
    /// in files, so tables saved before it existed load (and interpolate linearly).
    #[cfg_attr(
        feature = "serde",
        serde(default, skip_serializing_if = "Vec::is_empty")
    )]
    pub slopes: Vec<f64>,
}

/// Cubic Hermite basis at `w ∈ [0, 1]` on a step `h`: the value is
/// `c0·a + c1·b + d0·a' + d1·b'` for node values a, b and node slopes a', b'.
#[inline]
pub fn hermite_weights(w: f64, h: f64) -> [f64; 4] {
    crate::embedded::tables::hermite_weights(w, h)
}

impl Table {
    /// A table, checked.
    pub fn new(t0: f64, h: f64, width: usize, values: Vec<f64>) -> Result<Self> {
        if width == 0 || values.is_empty() || !values.len().is_multiple_of(width) {
            return Err(Error::shape(
                "table",
                alloc::format!("a multiple of {width}"),
                values.len(),
            ));
        }
        crate::error::check_finite("table", &values)?;
        let rows = values.len() / width;
        if rows > 1 && !(h.is_finite() && h > 0.0) {
            return Err(Error::value(
                "table.h",
                alloc::format!("grid step {h} must be > 0"),
            ));
        }
        Ok(Table {
            t0,
            h,
            width,
            values,
            slopes: Vec::new(),
        })
    }

    /// The same table with node slopes (d/dt of each value), interpolated by cubic Hermite.
    pub fn with_slopes(mut self, slopes: Vec<f64>) -> Result<Self> {
        if slopes.len() != self.values.len() {
            return Err(Error::shape(
                "table.slopes",
                self.values.len(),
                slopes.len(),
            ));
        }
        crate::error::check_finite("table.slopes", &slopes)?;
        self.slopes = slopes;
        Ok(self)
    }

    /// A checked copy of a table given as plain data (a file, a struct literal).
    pub fn validated(&self) -> Result<Self> {
        let t = Table::new(self.t0, self.h, self.width, self.values.clone())?;
        if self.slopes.is_empty() {
            Ok(t)
        } else {
            t.with_slopes(self.slopes.clone())
        }
    }

    /// Whether the table interpolates by cubic Hermite (it has slopes).
    #[inline]
    pub fn is_hermite(&self) -> bool {
        !self.slopes.is_empty()
    }

    /// Slopes of row `i` (empty if the table has none).
    pub fn slope_row(&self, i: usize) -> &[f64] {
        if self.slopes.is_empty() {
            &[]
        } else {
            &self.slopes[i * self.width..(i + 1) * self.width]
        }
    }

    /// A constant row.
    pub fn constant(row: &[f64]) -> Result<Self> {
        Self::new(0.0, 1.0, row.len(), row.to_vec())
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.values.len() / self.width
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.values[i * self.width..(i + 1) * self.width]
    }

    /// The table as the borrowed view the firmware loop reads: one interpolation code for both
    /// loops (they agree bit for bit).
    #[inline]
    pub fn view(&self) -> crate::embedded::TableView<'_, f64> {
        crate::embedded::TableView {
            t0: self.t0,
            h: self.h,
            rows: self.rows(),
            width: self.width,
            values: &self.values,
            slopes: &self.slopes,
        }
    }

    /// The row `i` and weight `w` with value `(1 − w)·row(i) + w·row(i+1)` at `t` (clamped
    /// outside the grid); needs at least two rows.
    #[inline]
    pub fn locate(&self, t: f64) -> (usize, f64) {
        self.view().locate(t)
    }

    /// The value at `t` of a one-column table (clamped outside the grid).
    #[inline]
    pub fn eval1(&self, t: f64) -> f64 {
        let v = &self.values[..];
        if v.len() == 1 {
            return v[0];
        }
        // The view's lookup without building it (the loop evaluates β(t) and b(t) every
        // sample): the row count without a division for one column.
        let rows = if self.width == 1 {
            v.len()
        } else {
            self.rows()
        };
        let (i, w) = tables::locate(self.t0, self.h, rows, t);
        tables::interp1(v, &self.slopes, self.h, i, w)
    }

    /// Interpolates at `t` into `out` (`width` long); clamps outside the grid. Allocation-free.
    #[inline]
    pub fn eval_into(&self, t: f64, out: &mut [f64]) {
        self.view().eval_into(t, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn interpolates_and_clamps() {
        let t = Table::new(0.0, 0.5, 2, alloc::vec![0.0, 1.0, 1.0, 3.0, 2.0, 5.0]).unwrap();
        let mut o = [0.0; 2];
        t.eval_into(0.25, &mut o);
        assert_eq!(o, [0.5, 2.0]);
        t.eval_into(9.0, &mut o);
        assert_eq!(o, [2.0, 5.0]);
        t.eval_into(-1.0, &mut o);
        assert_eq!(o, [0.0, 1.0]);
        t.eval_into(1.0, &mut o);
        assert_eq!(o, [2.0, 5.0]);
    }

    /// `Table::eval1` (the loop's β(t), b(t)) gives the numbers of the view's lookup bit for bit:
    /// inside, at the nodes, outside the grid, at NaN; linear and Hermite; from 2 to 700 rows.
    #[test]
    fn eval1_equals_the_views_lookup() {
        for rows in [2usize, 3, 17, 501, 700] {
            let vals: alloc::vec::Vec<f64> =
                (0..rows).map(|i| (i as f64 * 0.37).sin() + 1.5).collect();
            let slopes = vals.iter().map(|v| v.cos()).collect();
            let lin = Table::new(-0.25, 0.013, 1, vals).unwrap();
            let her = lin.clone().with_slopes(slopes).unwrap();
            let end = -0.25 + 0.013 * (rows - 1) as f64;
            let mut ts: alloc::vec::Vec<f64> = (0..400)
                .map(|k| -0.5 + (end + 0.5) * k as f64 / 397.0)
                .collect();
            ts.extend((0..rows).map(|i| -0.25 + 0.013 * i as f64));
            ts.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0, 1e300]);
            for tab in [&lin, &her] {
                for &t in &ts {
                    let (a, b) = (tab.eval1(t), tab.view().eval1(t));
                    assert!(
                        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                        "{rows} {t}"
                    );
                }
            }
        }
    }

    /// With slopes, a cubic is reproduced exactly between nodes (Hermite is exact to degree 3),
    /// where linear interpolation is off by O(h²).
    #[test]
    fn hermite_is_exact_for_cubics() {
        let f = |t: f64| 1.0 - 2.0 * t + 0.5 * t * t * t;
        let df = |t: f64| -2.0 + 1.5 * t * t;
        let h = 0.25;
        let nodes: alloc::vec::Vec<f64> = (0..9).map(|i| i as f64 * h).collect();
        let lin = Table::new(0.0, h, 1, nodes.iter().map(|&t| f(t)).collect()).unwrap();
        let her = lin
            .clone()
            .with_slopes(nodes.iter().map(|&t| df(t)).collect())
            .unwrap();
        let (mut e_lin, mut e_her) = (0.0f64, 0.0f64);
        for k in 0..80 {
            let t = 0.0137 + k as f64 * 0.025;
            let mut o = [0.0];
            her.eval_into(t, &mut o);
            e_her = e_her
                .max((o[0] - f(t)).abs())
                .max((her.eval1(t) - f(t)).abs());
            e_lin = e_lin.max((lin.eval1(t) - f(t)).abs());
        }
        assert!(e_her < 1e-13, "hermite error {e_her}");
        assert!(e_lin > 1e-3, "linear error {e_lin}");
        assert!(her.clone().with_slopes(alloc::vec![0.0; 3]).is_err());
        assert!(her.validated().is_ok());
    }
}
