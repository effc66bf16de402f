//! # oism-core
//!
//! The run-time half of oism (Bejarano, Poznyak & Fridman, ACC 2007): the fixed-step loop that
//! combines the hierarchical sliding-mode observer, the output integral sliding mode (OISM) term
//! and the min-max LQ gain schedule. `no_std` + `alloc`: buffers are allocated once when a
//! [`State`] is made, and `step` never allocates.
//!
//! Modules follow the paper's parts: [`model`] (the stacked plant, §II–III), [`oism`] (the output
//! integral sliding mode, §III), [`observer`] (the Luenberger prior and its estimators, one
//! module each, §IV), [`gains`] (time profiles of β and M_k) and `loop` ([`Controller`],
//! [`State`]: configuration, state and the step, docs/method.md §5).
#![cfg_attr(not(feature = "std"), no_std)]
extern crate alloc;

pub mod error;
pub mod gains;
pub mod r#loop;
pub mod model;
pub mod num;
pub mod observer;
pub use observer::finite_time;
pub mod oism;
pub mod schedule;
#[cfg(feature = "serde")]
pub mod serde_mat;

pub use error::{Error, Result};
pub use gains::Profile;
pub use model::{PlantBlocks, StackedPlant};
pub use observer::{Coordinates, Injection, Observer, ObserverConfig, ObserverState};
pub use oism::Switching;
pub use r#loop::{Controller, ControllerConfig, State, DEFAULT_DIVERGENCE_LIMIT};
pub use schedule::Table;
