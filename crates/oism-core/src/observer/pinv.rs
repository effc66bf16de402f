//! How the loop applies the observer's pseudo-inverse (paper eq. (47), docs/method.md §3.3):
//! `x̂ = x̃ + H⁺ V` with `V = [y − C x̃; v̄^1; …; v̄^l]`, as one dense product or, for large
//! stacks, as block-diagonal plus low rank.
use crate::model::StackedPlant;
use crate::num;
use alloc::vec;
use nalgebra::DMatrix;

/// How the loop applies `H⁺` to `V = [y − C x̃; v̄^1; …; v̄^l]`.
///
/// `H = [C; CÃ; …; CÃ^l]` is `H_0 = [C; CA; …; CA^l]` — block diagonal, plant by plant, after a
/// permutation of its rows — plus a correction whose columns lie in the span of the
/// `C A^i B` (Ã = A − B G C A), of rank ≤ m l(l+1)/2. So when every plant block
/// `H_0a = [C_a; C_a A_a; …; C_a A_a^l]` has full column rank, `H⁺ − blkdiag(H_0a⁺)` has rank
/// ≤ 3 m l(l+1)/2 (through `(H'H)⁻¹`), and `H⁺ V` costs `Σ_a n_a (l+1) p_a + r (n̄ + (l+1)p̄)`
/// instead of `n̄ (l+1) p̄`. The factors are found numerically (SVD of the difference, checked
/// to reproduce H⁺ to 1e-12 relative) and used only when they are cheaper, from n̄ ≥ 32 on.
#[derive(Debug, Clone)]
pub(super) enum PinvApply {
    /// n̄ × (l+1)p̄.
    Dense(num::DenseOp),
    /// `H⁺ = D + U W'`.
    Structured {
        /// Per plant `H_0a⁺` (n_a × (l+1)p_a, row-major; columns level by level).
        d: alloc::vec::Vec<alloc::vec::Vec<f64>>,
        /// U (n̄ × r) and W' (r × (l+1)p̄), row-major.
        u: alloc::vec::Vec<f64>,
        wt: alloc::vec::Vec<f64>,
        r: usize,
    },
}

impl PinvApply {
    pub(super) fn rank(&self) -> usize {
        match self {
            PinvApply::Dense(_) => 0,
            PinvApply::Structured { r, .. } => *r,
        }
    }

    pub(super) fn structured(plant: &StackedPlant, h_pinv: &DMatrix<f64>) -> Option<PinvApply> {
        let (n, p, l) = (plant.n(), plant.p(), plant.observability_index());
        if n < num::COLUMN_FORM_ROWS {
            return None;
        }
        let pp = (l + 1) * p;
        let (xo, yo) = (plant.x_offsets(), plant.y_offsets());
        let mut dmat = DMatrix::<f64>::zeros(n, pp);
        let mut d = vec![];
        for (a, bl) in plant.blocks().iter().enumerate() {
            let (na, pa) = (bl.a.nrows(), bl.c.nrows());
            let mut h0 = DMatrix::<f64>::zeros((l + 1) * pa, na);
            let mut blk = bl.c.clone();
            for k in 0..=l {
                h0.rows_mut(k * pa, pa).copy_from(&blk);
                blk = &blk * &bl.a;
            }
            if num::rank(&h0) < na {
                return None;
            }
            let da = num::pinv(&h0);
            for i in 0..na {
                for k in 0..=l {
                    for j in 0..pa {
                        dmat[(xo[a] + i, k * p + yo[a] + j)] = da[(i, k * pa + j)];
                    }
                }
            }
            d.push(num::row_major(&da));
        }
        let e = h_pinv - &dmat;
        let svd = e.svd(true, true);
        let (uu, vt) = (svd.u?, svd.v_t?);
        let scale = h_pinv.norm();
        let keep: alloc::vec::Vec<usize> = (0..svd.singular_values.len())
            .filter(|&i| svd.singular_values[i] > 1e-14 * scale)
            .collect();
        let r = keep.len();
        let cost = d.iter().map(|b| b.len()).sum::<usize>() + r * (n + pp);
        // Below COLUMN_FORM_ROWS states the dense product runs by columns with its result in
        // registers, which beats the block loops whatever the count (measured on docs/method.md §6).
        if n < num::COLUMN_FORM_ROWS || 4 * cost > 3 * n * pp {
            return None;
        }
        let mut u = vec![0.0; n * r];
        let mut wt = vec![0.0; r * pp];
        for (c, &i) in keep.iter().enumerate() {
            for row in 0..n {
                u[row * r + c] = uu[(row, i)] * svd.singular_values[i];
            }
            for col in 0..pp {
                wt[c * pp + col] = vt[(i, col)];
            }
        }
        let mut rebuilt = dmat;
        for row in 0..n {
            for col in 0..pp {
                rebuilt[(row, col)] += (0..r)
                    .map(|c| u[row * r + c] * wt[c * pp + col])
                    .sum::<f64>();
            }
        }
        if (&rebuilt - h_pinv).amax() > 1e-12 * h_pinv.amax() {
            return None;
        }
        Some(PinvApply::Structured { d, u, wt, r })
    }

    /// `out += H⁺ v`; `tmp` has the rank's length.
    #[inline]
    pub(super) fn apply(&self, plant: &StackedPlant, v: &[f64], tmp: &mut [f64], out: &mut [f64]) {
        match self {
            PinvApply::Dense(h) => h.apply_acc(1.0, v, out),
            PinvApply::Structured { d, u, wt, r } => {
                let (xo, yo) = (plant.x_offsets(), plant.y_offsets());
                let p = plant.p();
                let levels = v.len() / p;
                for (a, da) in d.iter().enumerate() {
                    let (o, na) = (xo[a], xo[a + 1] - xo[a]);
                    let (oy, pa) = (yo[a], yo[a + 1] - yo[a]);
                    let cols = levels * pa;
                    for i in 0..na {
                        let row = &da[i * cols..(i + 1) * cols];
                        let mut acc = 0.0;
                        for k in 0..levels {
                            acc += num::dot(
                                &row[k * pa..(k + 1) * pa],
                                &v[k * p + oy..k * p + oy + pa],
                            );
                        }
                        out[o + i] += acc;
                    }
                }
                num::mat_vec(wt, v, &mut tmp[..*r]);
                num::mat_vec_acc(1.0, u, &tmp[..*r], out);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Coordinates, Injection, Observer, ObserverConfig};
    use crate::gains::Profile;
    use crate::model::{PlantBlocks, StackedPlant};
    use alloc::vec;
    use nalgebra::{DMatrix, DVector};

    /// N plants of n = 4, p = 2, m = 1 with entries from a fixed xorshift sequence.
    fn stack(np: usize) -> StackedPlant {
        let mut st = 0x2545_F491_4F6C_DD1Du64;
        let mut rnd = || {
            st ^= st << 13;
            st ^= st >> 7;
            st ^= st << 17;
            (st >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let blocks = (0..np)
            .map(|_| PlantBlocks {
                a: DMatrix::from_fn(4, 4, |i, j| rnd() - if i == j { 0.5 } else { 0.0 }),
                b: DMatrix::from_fn(4, 1, |_, _| rnd()),
                c: DMatrix::from_fn(2, 4, |_, _| rnd()),
            })
            .collect();
        StackedPlant::new(blocks).unwrap()
    }

    #[test]
    fn block_plus_low_rank_pinv_matches_the_dense_one() {
        let plant = stack(12); // n̄ = 48, l = 2: H is 144×48
        let (n, p, l) = (plant.n(), plant.p(), plant.observability_index());
        let cfg = ObserverConfig {
            l_gain: DMatrix::zeros(n, p),
            tau: 0.1,
            filter_order: 1,
            injection: Injection::UnitVector {
                gains: vec![Profile::Constant(1.0)],
            },
            coordinates: Coordinates::Paper,
            lag_compensation: false,
        };
        let obs = Observer::new(cfg, &plant, 1e-3).unwrap();
        assert!(obs.structured_pinv(), "l = {l}");
        assert!(obs.pinv_cost() < n * (l + 1) * p / 2, "{}", obs.pinv_cost());
        let v = DVector::from_fn((l + 1) * p, |i, _| (i as f64 * 0.7).sin());
        let mut out = vec![0.0; n];
        let mut tmp = vec![0.0; obs.apply.rank()];
        obs.apply.apply(&plant, v.as_slice(), &mut tmp, &mut out);
        let want = plant.h_pinv() * &v;
        let err = out
            .iter()
            .zip(want.iter())
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        assert!(err < 1e-11 * want.amax(), "error {err}");
        // Small systems keep the dense product.
        let small = stack(3);
        let cfg = ObserverConfig {
            l_gain: DMatrix::zeros(small.n(), small.p()),
            ..obs.config().clone()
        };
        assert!(!Observer::new(cfg, &small, 1e-3).unwrap().structured_pinv());
    }
}
