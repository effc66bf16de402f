//! The disturbance γ of the matched channel (docs/method.md §1.1, A2; §5.2) as test
//! signals: constant, sines, seeded random ramps between knots, or any function of (t, x); and
//! the small seeded rng ([`SplitMix64`]) that γ and the simulator's output noise draw from.
use oism_core::{Error, Result};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::sync::Arc;

// ---------------------------------------------------------------------------------------------
// A tiny PRNG.

/// SplitMix64 (Steele, Lea & Flood 2014; the seeding generator of `xoshiro`): a 64-bit state
/// advanced by the golden-ratio increment and mixed by two xor-shift-multiply rounds. Good enough
/// for test signals and random test systems; not for cryptography.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator with the given seed.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    /// The mixing function (a stateless hash of one word).
    pub fn mix(mut z: u64) -> u64 {
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        Self::mix(self.0)
    }
    /// Uniform in [0, 1) (53 bits).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// A stateless uniform number in [−1, 1] for (seed, knot, channel).
fn knot_value(seed: u64, knot: u64, channel: u64) -> f64 {
    let h = SplitMix64::mix(
        SplitMix64::mix(seed ^ 0x5851_F42D_4C95_7F2D)
            .wrapping_add(knot.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            ^ channel.wrapping_mul(0xD6E8_FEB8_6659_FD93),
    );
    ((h >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

// ---------------------------------------------------------------------------------------------
// γ.

/// An amplitude: one number for all m channels, or one per channel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Amplitude {
    /// The same on every channel.
    Scalar(f64),
    /// One per channel (length m).
    Vector(Vec<f64>),
}

impl Amplitude {
    fn get(&self, i: usize) -> f64 {
        match self {
            Amplitude::Scalar(a) => *a,
            Amplitude::Vector(v) => v[i],
        }
    }
    /// The Euclidean norm of the per-channel amplitudes over m channels (scaled by the largest,
    /// so `1e200` gives `1e200·√m`, not an overflow; +∞ only when the norm itself is beyond the
    /// float range).
    pub fn norm(&self, m: usize) -> f64 {
        match self {
            Amplitude::Scalar(a) => a.abs() * (m as f64).sqrt(),
            Amplitude::Vector(v) => crate::linalg::safe_norm_vec(&v[..m.min(v.len())]),
        }
    }
    fn validate(&self, name: &str, m: usize) -> Result<()> {
        match self {
            Amplitude::Scalar(a) => oism_core::error::check_finite(name, &[*a]),
            Amplitude::Vector(v) => {
                if v.len() != m {
                    return Err(Error::shape(
                        name,
                        format!("a scalar or ({m},)"),
                        format!("({},)", v.len()),
                    ));
                }
                oism_core::error::check_finite(name, v)
            }
        }
    }
}

/// A γ given as a function of (t, x) (for example a wrapped Python callable).
pub type GammaFn = Arc<dyn Fn(f64, &[f64]) -> Result<Vec<f64>> + Send + Sync>;

/// One sine term `a_i sin(ω t + φ)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sine {
    /// Amplitude.
    pub amplitude: Amplitude,
    /// Frequency ω (rad/s).
    pub omega: f64,
    /// Phase φ (rad).
    pub phase: f64,
}

/// The matched uncertainty γ(t, x) ∈ R^m, held over each sample. On channel i:
///
/// | variant | γ_i | bound on |γ| ([`Gamma::bound`]) |
/// |---|---|---|
/// | `Zero` | 0 | 0 |
/// | `Constant(a)` | a_i | |a| |
/// | `Sine` | a_i sin(ωt + φ) | |a| |
/// | `Sines` | Σ_j a_{j,i} sin(ω_j t + φ_j) | Σ_j |a_j| |
/// | `Random` | a_i·ρ_i(t), ρ_i ∈ [−1, 1] | |a| |
/// | `Tanh` | a_i tanh(c x_index) | |a| |
/// | `Function` | f(t, x) | unknown |
///
/// (`|a|` is the Euclidean norm over the m channels; a scalar amplitude a gives `|a| = a√m`.)
/// `Random`: on knots `t_j = j·interval` each channel takes an independent uniform value in
/// [−1, 1] from a stateless SplitMix64 hash of (seed, j, i); piecewise constant between knots,
/// or (`smooth`) blended by `(1 − cos πw)/2`, which is C¹ and stays within the knot values.
#[derive(Clone)]
pub enum Gamma {
    /// γ = 0.
    Zero,
    /// A constant.
    Constant(Amplitude),
    /// One sine.
    Sine(Sine),
    /// A sum of sines.
    Sines(Vec<Sine>),
    /// Bounded random, reproducible from the seed.
    Random {
        /// Amplitude a.
        amplitude: Amplitude,
        /// Seed.
        seed: u64,
        /// Knot spacing (s), > 0.
        interval: f64,
        /// Smooth blend between knots (else piecewise constant).
        smooth: bool,
    },
    /// State dependent `a_i tanh(c x_index)` (x is the stacked true state).
    Tanh {
        /// Amplitude a.
        amplitude: Amplitude,
        /// Slope c.
        c: f64,
        /// Index into the stacked state.
        index: usize,
    },
    /// Any function of (t, x) returning m numbers; its errors pass through
    /// [`simulate`](fn@super::simulate).
    Function(GammaFn),
}

impl fmt::Debug for Gamma {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Gamma::Zero => write!(f, "Zero"),
            Gamma::Constant(a) => write!(f, "Constant({a:?})"),
            Gamma::Sine(s) => write!(f, "Sine({s:?})"),
            Gamma::Sines(s) => write!(f, "Sines({s:?})"),
            Gamma::Random {
                amplitude,
                seed,
                interval,
                smooth,
            } => {
                write!(f, "Random {{ amplitude: {amplitude:?}, seed: {seed}, interval: {interval}, smooth: {smooth} }}")
            }
            Gamma::Tanh {
                amplitude,
                c,
                index,
            } => write!(
                f,
                "Tanh {{ amplitude: {amplitude:?}, c: {c}, index: {index} }}"
            ),
            Gamma::Function(_) => write!(f, "Function(..)"),
        }
    }
}

impl Gamma {
    /// `sin t` on every channel (the example of docs/method.md §6).
    pub fn sine(amplitude: f64, omega: f64, phase: f64) -> Self {
        Gamma::Sine(Sine {
            amplitude: Amplitude::Scalar(amplitude),
            omega,
            phase,
        })
    }

    /// Checks the parameters for m inputs and n̄ states.
    pub fn validate(&self, m: usize, n: usize) -> Result<()> {
        let fin = |name: &str, v: f64| oism_core::error::check_finite(name, &[v]);
        match self {
            Gamma::Zero | Gamma::Function(_) => Ok(()),
            Gamma::Constant(a) => a.validate("gamma.amplitude", m),
            Gamma::Sine(s) => {
                s.amplitude.validate("gamma.amplitude", m)?;
                fin("gamma.omega", s.omega)?;
                fin("gamma.phase", s.phase)
            }
            Gamma::Sines(v) => {
                for s in v {
                    s.amplitude.validate("gamma.amplitude", m)?;
                    fin("gamma.omega", s.omega)?;
                    fin("gamma.phase", s.phase)?;
                }
                Ok(())
            }
            Gamma::Random {
                amplitude,
                interval,
                ..
            } => {
                amplitude.validate("gamma.amplitude", m)?;
                if !(interval.is_finite() && *interval > 0.0) {
                    return Err(Error::value(
                        "gamma.interval",
                        format!("{interval} must be > 0"),
                    ));
                }
                Ok(())
            }
            Gamma::Tanh {
                amplitude,
                c,
                index,
            } => {
                amplitude.validate("gamma.amplitude", m)?;
                fin("gamma.c", *c)?;
                if *index >= n {
                    return Err(Error::value(
                        "gamma.index",
                        format!("{index} is not a state index (n̄ = {n})"),
                    ));
                }
                Ok(())
            }
        }
    }

    /// A bound on `|γ(t, x)|` over all t and x (None for `Function`); see the table above.
    pub fn bound(&self, m: usize) -> Option<f64> {
        match self {
            Gamma::Zero => Some(0.0),
            Gamma::Constant(a)
            | Gamma::Random { amplitude: a, .. }
            | Gamma::Tanh { amplitude: a, .. } => Some(a.norm(m)),
            Gamma::Sine(s) => Some(s.amplitude.norm(m)),
            Gamma::Sines(v) => Some(v.iter().map(|s| s.amplitude.norm(m)).sum()),
            Gamma::Function(_) => None,
        }
    }

    /// `out = γ(t, x)` (m).
    #[inline]
    pub fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) -> Result<()> {
        // One sine (the paper's γ) inline in the loop; the rest behind a call.
        if let Gamma::Sine(s) = self {
            let v = (s.omega * t + s.phase).sin();
            match &s.amplitude {
                Amplitude::Scalar(a) => out.iter_mut().for_each(|o| *o = a * v),
                Amplitude::Vector(a) => out.iter_mut().zip(a).for_each(|(o, a)| *o = a * v),
            }
            return Ok(());
        }
        self.eval_other(t, x, out)
    }

    fn eval_other(&self, t: f64, x: &[f64], out: &mut [f64]) -> Result<()> {
        let m = out.len();
        match self {
            Gamma::Zero => out.iter_mut().for_each(|o| *o = 0.0),
            Gamma::Constant(a) => (0..m).for_each(|i| out[i] = a.get(i)),
            Gamma::Sine(s) => {
                let v = (s.omega * t + s.phase).sin();
                (0..m).for_each(|i| out[i] = s.amplitude.get(i) * v);
            }
            Gamma::Sines(v) => {
                out.iter_mut().for_each(|o| *o = 0.0);
                for s in v {
                    let w = (s.omega * t + s.phase).sin();
                    (0..m).for_each(|i| out[i] += s.amplitude.get(i) * w);
                }
            }
            Gamma::Random {
                amplitude,
                seed,
                interval,
                smooth,
            } => {
                let s = (t / interval).max(0.0);
                let j = s.floor();
                let w = s - j;
                let j = j as u64;
                for i in 0..m {
                    let v0 = knot_value(*seed, j, i as u64);
                    let v = if *smooth {
                        let v1 = knot_value(*seed, j + 1, i as u64);
                        v0 + (v1 - v0) * 0.5 * (1.0 - (std::f64::consts::PI * w).cos())
                    } else {
                        v0
                    };
                    out[i] = amplitude.get(i) * v;
                }
            }
            Gamma::Tanh {
                amplitude,
                c,
                index,
            } => {
                let v = (c * x[*index]).tanh();
                (0..m).for_each(|i| out[i] = amplitude.get(i) * v);
            }
            Gamma::Function(f) => {
                let v = f(t, x)?;
                if v.len() != m {
                    return Err(Error::shape(
                        "gamma(t, x)",
                        format!("({m},)"),
                        format!("({},)", v.len()),
                    ));
                }
                oism_core::error::check_finite("gamma(t, x)", &v)?;
                out.copy_from_slice(&v);
            }
        }
        Ok(())
    }
}
