//! # oism-core
//!
//! The run-time half of oism (Bejarano, Poznyak & Fridman, ACC 2007): the fixed-step loop that
//! combines the hierarchical sliding-mode observer, the output integral sliding mode (OISM) term
//! and the min-max LQ gain schedule. `no_std`; with the `alloc` feature (in `std`, the
//! default) buffers are allocated once when a [`State`] is made, and `step` never allocates.
//!
//! Modules follow the paper's parts: [`model`] (the stacked plant, §II–III), [`oism`] (the output
//! integral sliding mode, §III), [`observer`] (the Luenberger prior and its estimators, one
//! module each, §IV), [`gains`] (time profiles of β and M_k) and `loop` ([`Controller`],
//! [`State`]: configuration, state and the step, docs/method.md §5).
//!
//! [`embedded`] is the firmware loop: the same step for the default (finite-time) controller
//! from borrowed tables with caller storage, in f32 or f64. It is all that is built without
//! `alloc` (`--no-default-features`), and it references no allocator.
#![cfg_attr(not(feature = "std"), no_std)]
#[cfg(feature = "alloc")]
extern crate alloc;

pub mod embedded;
#[cfg(feature = "alloc")]
pub mod error;
#[cfg(feature = "alloc")]
pub mod gains;
#[cfg(feature = "alloc")]
pub mod r#loop;
#[cfg(feature = "alloc")]
pub mod model;
#[cfg(feature = "alloc")]
pub mod num;
#[cfg(feature = "alloc")]
pub mod observer;
#[cfg(feature = "alloc")]
pub use observer::finite_time;
#[cfg(feature = "alloc")]
pub mod oism;
#[cfg(feature = "alloc")]
pub mod schedule;
#[cfg(feature = "serde")]
pub mod serde_mat;

#[cfg(feature = "alloc")]
pub use error::{Error, Result};
#[cfg(feature = "alloc")]
pub use gains::Profile;
#[cfg(feature = "alloc")]
pub use model::{PlantBlocks, StackedPlant};
#[cfg(feature = "alloc")]
pub use observer::{Coordinates, Injection, Observer, ObserverConfig, ObserverState};
#[cfg(feature = "alloc")]
pub use oism::Switching;
#[cfg(feature = "alloc")]
pub use r#loop::{Controller, ControllerConfig, State, DEFAULT_DIVERGENCE_LIMIT};
#[cfg(feature = "alloc")]
pub use schedule::Table;
