//! Owned tables (feature `alloc`): a built [`Controller`] converted to the embedded loop's
//! numbers in the scalar `T`, with every slice public (the exporter prints them).
use super::real::Real;
use super::tables::{
    ObserverTables, PlantTables, ProfileView, SwitchingLaw, TableView, Tables, WindowTable,
};
use crate::error::{Error, Result};
use crate::gains::Profile;
use crate::observer::Injection;
use crate::oism::Switching;
use crate::schedule::Table;
use crate::Controller;
use alloc::{format, vec, vec::Vec};
use nalgebra::DMatrix;

/// A [`TableView`] with its own storage.
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedTable<T> {
    /// First grid time (s).
    pub t0: T,
    /// Grid step (s).
    pub h: T,
    /// Rows.
    pub rows: usize,
    /// Numbers per row.
    pub width: usize,
    /// `rows × width`, row-major.
    pub values: Vec<T>,
    /// Node slopes, same layout (empty: linear).
    pub slopes: Vec<T>,
}

impl<T: Real> OwnedTable<T> {
    /// The table in `T`.
    pub fn from_table(t: &Table) -> Self {
        OwnedTable {
            t0: T::from_f64(t.t0),
            h: T::from_f64(t.h),
            rows: t.rows(),
            width: t.width,
            values: cast(&t.values),
            slopes: cast(&t.slopes),
        }
    }
    /// The borrowed view.
    pub fn view(&self) -> TableView<'_, T> {
        TableView {
            t0: self.t0,
            h: self.h,
            rows: self.rows,
            width: self.width,
            values: &self.values,
            slopes: &self.slopes,
        }
    }
}

/// A [`ProfileView`] with its own storage.
#[derive(Debug, Clone, PartialEq)]
pub enum OwnedProfile<T> {
    /// The same value at every t.
    Constant(T),
    /// `c0 + c1·exp(−rate·t)`.
    Exp {
        /// Value as t → ∞.
        c0: T,
        /// Extra value at t = 0.
        c1: T,
        /// Decay rate (1/s).
        rate: T,
    },
    /// A one-column table.
    Table(OwnedTable<T>),
}

impl<T: Real> OwnedProfile<T> {
    /// The profile in `T`.
    pub fn from_profile(p: &Profile) -> Self {
        match p {
            Profile::Constant(c) => OwnedProfile::Constant(T::from_f64(*c)),
            Profile::Exp { c0, c1, rate } => OwnedProfile::Exp {
                c0: T::from_f64(*c0),
                c1: T::from_f64(*c1),
                rate: T::from_f64(*rate),
            },
            Profile::Table(t) => OwnedProfile::Table(OwnedTable::from_table(t)),
        }
    }
    /// The borrowed view.
    pub fn view(&self) -> ProfileView<'_, T> {
        match self {
            OwnedProfile::Constant(c) => ProfileView::Constant(*c),
            OwnedProfile::Exp { c0, c1, rate } => ProfileView::Exp {
                c0: *c0,
                c1: *c1,
                rate: *rate,
            },
            OwnedProfile::Table(t) => ProfileView::Table(t.view()),
        }
    }
}

/// [`Tables`] with their own storage (field for field; see there for shapes and units).
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedTables<T> {
    /// n̄.
    pub n: usize,
    /// m.
    pub m: usize,
    /// p̄.
    pub p: usize,
    /// dt (s).
    pub dt: T,
    /// Horizon T (s).
    pub horizon: T,
    /// Gain schedule, width m(n̄+1).
    pub schedule: OwnedTable<T>,
    /// d(t), width n̄.
    pub d: OwnedTable<T>,
    /// β(t).
    pub beta: OwnedProfile<T>,
    /// β(t) after a fall-back.
    pub beta_fallback: Option<OwnedProfile<T>>,
    /// The law of u1.
    pub switching: SwitchingLaw<T>,
    /// Divergence threshold.
    pub divergence_limit: T,
    /// [`PlantTables::x_offsets`].
    pub x_offsets: Vec<usize>,
    /// [`PlantTables::y_offsets`].
    pub y_offsets: Vec<usize>,
    /// [`PlantTables::a_blocks`].
    pub a_blocks: Vec<T>,
    /// [`PlantTables::c_blocks`].
    pub c_blocks: Vec<T>,
    /// [`PlantTables::b`].
    pub b: Vec<T>,
    /// [`PlantTables::g`].
    pub g: Vec<T>,
    /// [`PlantTables::gc`].
    pub gc: Vec<T>,
    /// [`PlantTables::gca`].
    pub gca: Vec<T>,
    /// [`PlantTables::cb`].
    pub cb: Vec<T>,
    /// [`PlantTables::atb`].
    pub atb: Vec<T>,
    /// [`ObserverTables::l_gain`].
    pub l_gain: Vec<T>,
    /// [`ObserverTables::hold`].
    pub hold: Vec<T>,
    /// [`ObserverTables::taylor`].
    pub taylor: usize,
    /// [`ObserverTables::e_delta`].
    pub e_delta: Vec<T>,
    /// [`ObserverTables::gamma`].
    pub gamma: Vec<T>,
    /// [`ObserverTables::phi_delta`].
    pub phi_delta: Vec<T>,
    /// [`ObserverTables::windows`].
    pub windows: Vec<WindowTable<T>>,
    /// [`ObserverTables::window_blocks`].
    pub window_blocks: Vec<T>,
    /// [`ObserverTables::bound`].
    pub bound: OwnedProfile<T>,
}

fn cast<T: Real>(v: &[f64]) -> Vec<T> {
    v.iter().map(|x| T::from_f64(*x)).collect()
}

fn rm<T: Real>(m: &DMatrix<f64>) -> Vec<T> {
    cast(&crate::num::row_major(m))
}

impl<T: Real> OwnedTables<T> {
    /// The borrowed tables the step runs on.
    pub fn tables(&self) -> Tables<'_, T> {
        Tables {
            n: self.n,
            m: self.m,
            p: self.p,
            dt: self.dt,
            horizon: self.horizon,
            schedule: self.schedule.view(),
            d: self.d.view(),
            beta: self.beta.view(),
            beta_fallback: self.beta_fallback.as_ref().map(|b| b.view()),
            switching: self.switching,
            divergence_limit: self.divergence_limit,
            plant: PlantTables {
                x_offsets: &self.x_offsets,
                y_offsets: &self.y_offsets,
                a_blocks: &self.a_blocks,
                c_blocks: &self.c_blocks,
                b: &self.b,
                g: &self.g,
                gc: &self.gc,
                gca: &self.gca,
                cb: &self.cb,
                atb: &self.atb,
            },
            observer: ObserverTables {
                l_gain: &self.l_gain,
                hold: &self.hold,
                taylor: self.taylor,
                e_delta: &self.e_delta,
                gamma: &self.gamma,
                phi_delta: &self.phi_delta,
                windows: &self.windows,
                window_blocks: &self.window_blocks,
                bound: self.bound.view(),
            },
        }
    }

    /// Zeroed state storage of [`Tables::state_len`] scalars.
    pub fn state_buffer(&self) -> Vec<T> {
        vec![T::ZERO; self.tables().state_len()]
    }

    /// Bytes of the tables' numbers (scalars and indices; what a firmware image stores).
    pub fn size_bytes(&self) -> usize {
        let scalars = self.schedule.values.len()
            + self.schedule.slopes.len()
            + self.d.values.len()
            + self.d.slopes.len()
            + profile_len(&self.beta)
            + self.beta_fallback.as_ref().map_or(0, profile_len)
            + self.a_blocks.len()
            + self.c_blocks.len()
            + self.b.len()
            + self.g.len()
            + self.gc.len()
            + self.gca.len()
            + self.cb.len()
            + self.atb.len()
            + self.l_gain.len()
            + self.hold.len()
            + self.e_delta.len()
            + self.gamma.len()
            + self.phi_delta.len()
            + self.window_blocks.len()
            + profile_len(&self.bound)
            + 2 * self.windows.len();
        let indices = self.x_offsets.len() + self.y_offsets.len() + 3 * self.windows.len();
        scalars * core::mem::size_of::<T>() + indices * core::mem::size_of::<usize>()
    }
}

fn profile_len<T>(p: &OwnedProfile<T>) -> usize {
    match p {
        OwnedProfile::Table(t) => t.values.len() + t.slopes.len(),
        _ => 3,
    }
}

fn injection_name(i: &Injection) -> &'static str {
    match i {
        Injection::UnitVector { .. } => "the unit_vector hierarchy",
        Injection::SuperTwisting { .. } => "the super_twisting hierarchy",
        Injection::Differentiator { .. } => "the differentiator",
        Injection::FiniteTime { .. } => "finite_time",
    }
}

impl Controller {
    /// The controller as embedded tables in the scalar `T` (f64 → T rounded to nearest),
    /// checked with [`Tables::validate`]. Only the finite-time estimator (the default) is
    /// supported; the others give [`Error::Value`] naming `observer.injection`.
    pub fn embedded<T: Real>(&self) -> Result<OwnedTables<T>> {
        let cfg = self.config();
        let Some(ft) = self.observer().finite_time() else {
            return Err(Error::value(
                "observer.injection",
                format!(
                    "embedded export supports the finite_time estimator (the default); this controller uses {}",
                    injection_name(&cfg.observer.injection)
                ),
            ));
        };
        let plant = self.plant();
        let (n, p) = (plant.n(), plant.p());
        let f = T::from_f64;
        let mut window_blocks = Vec::with_capacity(ft.stored());
        for w in ft.windows() {
            for b in &w.blocks {
                window_blocks.extend(b.iter().map(|v| f(*v)));
            }
        }
        let windows = ft
            .windows()
            .iter()
            .map(|w| WindowTable {
                window: w.spec.window,
                spacing: w.spec.spacing,
                points: w.points(),
                residual_tol: f(w.spec.residual_tol),
                error_bound: f(w.spec.error_bound),
            })
            .collect();
        let (e_delta, gamma, phi_delta) = match &ft.dense {
            Some(d) => (
                cast(&d.e.to_row_major(n)),
                cast(&d.gamma.to_row_major(n)),
                cast(&d.phi.to_row_major(n)),
            ),
            None => (Vec::new(), Vec::new(), Vec::new()),
        };
        debug_assert_eq!(window_blocks.len(), ft.stored());
        let out = OwnedTables {
            n,
            m: plant.m(),
            p,
            dt: f(cfg.dt),
            horizon: f(cfg.horizon),
            schedule: OwnedTable::from_table(&cfg.schedule),
            d: OwnedTable::from_table(&cfg.d),
            beta: OwnedProfile::from_profile(&cfg.beta),
            beta_fallback: cfg.beta_fallback.as_ref().map(OwnedProfile::from_profile),
            switching: match cfg.switching {
                Switching::Unit => SwitchingLaw::Unit,
                Switching::BoundaryLayer { width } => {
                    SwitchingLaw::BoundaryLayer { width: f(width) }
                }
            },
            divergence_limit: f(cfg.divergence_limit),
            x_offsets: plant.x_off.clone(),
            y_offsets: plant.y_off.clone(),
            a_blocks: plant.a_rm.iter().flatten().map(|v| f(*v)).collect(),
            c_blocks: plant.c_rm.iter().flatten().map(|v| f(*v)).collect(),
            b: rm(plant.b()),
            g: cast(&plant.g_rm),
            gc: cast(&plant.gc_rm),
            gca: cast(&plant.gca_rm),
            cb: rm(plant.cb()),
            atb: rm(plant.a_tilde_b()),
            l_gain: rm(&cfg.observer.l_gain),
            hold: cast(&ft.hold.to_row_major(n)),
            taylor: ft.taylor_order(),
            e_delta,
            gamma,
            phi_delta,
            windows,
            window_blocks,
            bound: OwnedProfile::from_profile(ft.bound()),
        };
        out.tables().validate().map_err(|e| match e {
            // A number the scalar cannot hold (an f64 beyond the f32 range).
            nf @ super::StepError::NotFinite { .. } => {
                let e: Error = nf.into();
                match e {
                    Error::Value { name, message } => Error::value(
                        &name,
                        format!("{message} in the embedded tables' scalar (out of its range?)"),
                    ),
                    e => e,
                }
            }
            e => e.into(),
        })?;
        Ok(out)
    }
}
