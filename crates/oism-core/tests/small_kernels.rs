//! The small-n̄ kernels of the step give the numbers of the kernels they replace, bit for bit:
//! `num::SmallUpdate` (the finite-time update and C block by block), `DenseOp::apply_acc_inline`
//! and `num::dot4` (so that `Controller::step` and `embedded` keep agreeing).
use nalgebra::DMatrix;
use oism_core::model::{PlantBlocks, StackedPlant};
use oism_core::num::{self, DenseOp, SmallUpdate};

fn rng(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }
}

fn mat(r: usize, c: usize, f: &mut impl FnMut() -> f64) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| f())
}

#[test]
fn small_update_is_the_dense_operators_in_turn() {
    let mut f = rng(7);
    for (n, p) in [(1, 1), (3, 2), (9, 6), (16, 4), (31, 5)] {
        let (l, e, g, phi) = (
            mat(n, p, &mut f),
            mat(n, n, &mut f),
            mat(n, n, &mut f),
            mat(n, n, &mut f),
        );
        let su = SmallUpdate::new(&l, &e, &g, &phi).expect("small");
        let ey: Vec<f64> = (0..p).map(|_| f()).collect();
        let fo: Vec<f64> = (0..n).map(|_| f()).collect();
        let x0: Vec<f64> = (0..n).map(|_| 10.0 * f()).collect();
        let r0: Vec<f64> = (0..n).map(|_| f()).collect();
        // The reference: the DenseOp products of the loop's dense branch.
        let (lo, eo, go, po) = (
            DenseOp::new(&l),
            DenseOp::new(&e),
            DenseOp::new(&g),
            DenseOp::new(&phi),
        );
        let mut w = fo.clone();
        lo.apply_acc(1.0, &ey, &mut w);
        let mut v = vec![0.0; n];
        eo.apply_acc(1.0, &x0, &mut v);
        go.apply_acc(1.0, &w, &mut v);
        let x: Vec<f64> = x0.iter().zip(&v).map(|(a, b)| a + b).collect();
        let mut v = vec![0.0; n];
        po.apply_acc(1.0, &r0, &mut v);
        let r: Vec<f64> = r0.iter().zip(&v).map(|(a, b)| a + b).collect();
        let (mut w2, mut x2, mut r2) = (vec![0.0; n], x0.clone(), r0.clone());
        su.apply(&ey, &fo, &mut w2, &mut x2, Some(&mut r2));
        assert_eq!((&w2, &x2, &r2), (&w, &x, &r), "n = {n}");
        let (mut x3, r3) = (x0.clone(), r0.clone());
        su.apply(&ey, &fo, &mut w2, &mut x3, None);
        assert_eq!((&x3, &r3), (&x, &r0), "n = {n}");
    }
    assert!(SmallUpdate::new(
        &DMatrix::zeros(32, 1),
        &DMatrix::zeros(32, 32),
        &DMatrix::zeros(32, 32),
        &DMatrix::zeros(32, 32)
    )
    .is_none());
}

#[test]
fn c_block_by_block_is_the_plants_product() {
    let mut f = rng(11);
    for (pa, na, k) in [(1, 1, 3), (2, 3, 3), (6, 6, 2), (3, 5, 4)] {
        let blocks: Vec<PlantBlocks> = (0..k)
            .map(|_| PlantBlocks {
                a: mat(na, na, &mut f),
                b: DMatrix::from_fn(na, 1, |i, _| if i + 1 == na { 1.0 } else { 0.0 }),
                c: mat(pa, na, &mut f),
            })
            .collect();
        let Ok(pl) = StackedPlant::new(blocks) else {
            continue;
        };
        let n = pl.n();
        let z = DMatrix::zeros(n, n);
        let c: Vec<f64> = pl
            .blocks()
            .iter()
            .flat_map(|b| num::row_major(&b.c))
            .collect();
        let su = SmallUpdate::new(&DMatrix::zeros(n, pl.p()), &z, &z, &z)
            .unwrap()
            .with_c_blocks(c, pa, na);
        let x: Vec<f64> = (0..n).map(|_| f()).collect();
        let (mut want, mut got) = (vec![0.0; pl.p()], vec![0.0; pl.p()]);
        pl.c_into(&x, &mut want);
        assert!(su.c_into(&x, &mut got));
        assert_eq!(got, want, "{pa}x{na}");
    }
}

#[test]
fn inline_column_form_and_dot4_are_the_shared_kernels() {
    let mut f = rng(3);
    for rows in [1, 6, 9, 31, 40] {
        for cols in [1, 3, 9] {
            let op = DenseOp::new(&mat(rows, cols, &mut f));
            let x: Vec<f64> = (0..cols).map(|_| f()).collect();
            let o0: Vec<f64> = (0..rows).map(|_| f()).collect();
            let (mut a, mut b) = (o0.clone(), o0.clone());
            op.apply_acc(-1.0, &x, &mut a);
            op.apply_acc_inline(-1.0, &x, &mut b);
            assert_eq!(a, b, "{rows}x{cols}");
        }
    }
    for n in 1..40 {
        let r: Vec<Vec<f64>> = (0..4).map(|_| (0..n).map(|_| f()).collect()).collect();
        let x: Vec<f64> = (0..n).map(|_| f()).collect();
        let d = num::dot4([&r[0], &r[1], &r[2], &r[3]], &x);
        for k in 0..4 {
            assert_eq!(d[k], num::dot(&r[k], &x), "n = {n}");
        }
    }
}

/// One column (m = 1) takes its own path in the fixed-row kernels (below 32 rows): the numbers
/// of the general column loop `num::cm_mat_vec_acc`, alone, on a copy and two in turn.
#[test]
fn one_column_is_the_column_loop() {
    let mut f = rng(5);
    for rows in 1..32 {
        for cols in [1, 2] {
            let (m1, m2) = (mat(rows, cols, &mut f), mat(rows, cols, &mut f));
            let (op1, op2) = (DenseOp::new(&m1), DenseOp::new(&m2));
            let x1: Vec<f64> = (0..cols).map(|_| f()).collect();
            let x2: Vec<f64> = (0..cols).map(|_| f()).collect();
            let base: Vec<f64> = (0..rows).map(|_| f()).collect();
            let mut want = base.clone();
            num::cm_mat_vec_acc(-0.5, m1.as_slice(), &x1, &mut want);
            let mut got = base.clone();
            op1.apply_acc_inline(-0.5, &x1, &mut got);
            assert_eq!(got, want, "{rows}x{cols}");
            let mut got = vec![0.0; rows];
            op1.apply_from_inline(&base, -0.5, &x1, &mut got);
            assert_eq!(got, want, "{rows}x{cols}");
            let mut want = base.clone();
            num::cm_mat_vec_acc(1.0, m1.as_slice(), &x1, &mut want);
            num::cm_mat_vec_acc(1.0, m2.as_slice(), &x2, &mut want);
            DenseOp::apply2_from_inline(&base, (&op1, &x1), (&op2, &x2), &mut got);
            assert_eq!(got, want, "{rows}x{cols}");
        }
    }
}

/// `num::all_finite_small` is `iter().all(is_finite)` at every length and position of a NaN
/// or an infinity; `num::index_f64` is `k as f64`.
#[test]
fn finiteness_and_index_conversion() {
    let mut f = rng(7);
    for n in 0..40 {
        for bad in [
            None,
            Some(f64::NAN),
            Some(f64::INFINITY),
            Some(f64::NEG_INFINITY),
        ] {
            for at in 0..n.max(1) {
                let mut v: Vec<f64> = (0..n).map(|_| f()).collect();
                if let (Some(b), true) = (bad, n > 0) {
                    v[at] = b;
                }
                let want = v.iter().all(|x| x.is_finite());
                assert_eq!(num::all_finite_small(&v), want, "n {n} at {at} {bad:?}");
            }
        }
    }
    for k in [0, 1, 12_345, (1 << 53) + 1, i64::MAX as usize] {
        assert_eq!(num::index_f64(k).to_bits(), (k as f64).to_bits(), "{k}");
    }
}
