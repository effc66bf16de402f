//! # oism-ffi
//!
//! The C ABI of the firmware loop [`oism_core::embedded`] (docs/embedded.md), in f64
//! (`oism_*`) and f32 (`oism_*_f32`). Header: `include/oism.h` (cbindgen, checked in; the test
//! `tests/header.rs` fails when it is out of date).
//!
//! - [`OismTables`]: the controller as C data — pointers and lengths, as `oism export --c`
//!   prints it (`static const` arrays). It mirrors [`oism_core::embedded::Tables`] field for
//!   field; the enums become a `kind` tag (`OISM_PROFILE_*`, `OISM_SWITCHING_*`).
//! - Storage: `oism_state_len(tables)` scalars of the caller's (e.g. a `static double[]`), that
//!   stay at the same address from `oism_init` on: a fixed header of
//!   [`OISM_STATE_HEADER_BYTES`] (the state's counters and what identifies it) then the
//!   scalars of [`Tables::state_len`]. No allocation anywhere.
//! - `oism_init(tables, storage, len, y0, x_tilde0)` validates the tables once and starts the
//!   state; `oism_step(tables, storage, len, k, y, u)` runs sample k (`t = k·dt`): reads y
//!   (p̄), writes u (m). Both return an [`OismStatus`] (0 = `OISM_OK`).
//!
//! The step refuses tables other than the ones the state was started with (the same address),
//! storage that moved, and storage that was never started; a diverged state stays refused
//! until `oism_init` again.
#![cfg_attr(not(feature = "std"), no_std)]

use core::mem::size_of;
use core::slice;
use oism_core::embedded::{
    ObserverTables, PlantTables, ProfileView, Real, State, StepError, SwitchingLaw, TableView,
    Tables, WindowTable,
};

/// The most windows a finite-time estimator has (`oism_core::finite_time::MAX_WINDOWS`).
pub const OISM_MAX_WINDOWS: usize = 64;

/// Bytes at the start of the storage that hold the state's header (counters, the addresses it
/// was started with); the scalars follow. The same on every target.
pub const OISM_STATE_HEADER_BYTES: usize = 256;

/// What a call returns.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OismStatus {
    /// Success.
    OismOk = 0,
    /// A pointer argument is NULL (with a nonzero length).
    OismErrNull = 1,
    /// The tables do not validate (a length or a value out of range).
    OismErrTables = 2,
    /// The storage is shorter than `oism_state_len(tables)`.
    OismErrStorage = 3,
    /// y, y0 or x_tilde0 has a NaN or ±∞ entry.
    OismErrNotFinite = 4,
    /// The loop diverged (|x̂|, |u| or |σ| non-finite or above the tables' divergence limit);
    /// the state must be started again.
    OismErrDivergence = 5,
    /// The storage was not started by `oism_init` with these tables at this address (or it
    /// diverged).
    OismErrState = 6,
}

/// [`OismProfileT::kind`]: no profile (only for `beta_fallback`: β applies).
pub const OISM_PROFILE_NONE: u32 = 0;
/// [`OismProfileT::kind`]: `c0` at every t.
pub const OISM_PROFILE_CONSTANT: u32 = 1;
/// [`OismProfileT::kind`]: `c0 + c1·exp(−rate·t)`.
pub const OISM_PROFILE_EXP: u32 = 2;
/// [`OismProfileT::kind`]: the one-column `table`.
pub const OISM_PROFILE_TABLE: u32 = 3;
/// [`OismSwitchingT::kind`]: `u1 = −β unit(s)`.
pub const OISM_SWITCHING_UNIT: u32 = 0;
/// [`OismSwitchingT::kind`]: `u1 = −β s / max(|s|, φ)`, `φ = width·β(t)·dt`.
pub const OISM_SWITCHING_BOUNDARY_LAYER: u32 = 1;

/// A table on the uniform grid `t0 + i·h` ([`TableView`]).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct OismTableT<T> {
    /// First grid time (s).
    pub t0: T,
    /// Grid step (s).
    pub h: T,
    /// Rows (≥ 1).
    pub rows: usize,
    /// Numbers per row.
    pub width: usize,
    /// `rows·width` values, row-major.
    pub values: *const T,
    /// Entries of `values`.
    pub values_len: usize,
    /// Node slopes, the same layout (NULL and 0: linear interpolation).
    pub slopes: *const T,
    /// Entries of `slopes`.
    pub slopes_len: usize,
}

/// A gain of time ([`ProfileView`]).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct OismProfileT<T> {
    /// `OISM_PROFILE_*`.
    pub kind: u32,
    /// The constant, or c0.
    pub c0: T,
    /// c1 (exp).
    pub c1: T,
    /// rate (exp, 1/s).
    pub rate: T,
    /// The table (table).
    pub table: OismTableT<T>,
}

/// The law of u1.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct OismSwitchingT<T> {
    /// `OISM_SWITCHING_*`.
    pub kind: u32,
    /// φ in units of β(t)·dt (boundary layer).
    pub width: T,
}

/// One finite-time window ([`WindowTable`]).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct OismWindowT<T> {
    /// K, the sample its estimate is ready at.
    pub window: usize,
    /// Δ, samples between two points.
    pub spacing: usize,
    /// K/Δ + 1.
    pub points: usize,
    /// Bound on the output residual (∞: unchecked).
    pub residual_tol: T,
    /// Designed bound on its estimate's error (∞: unchecked).
    pub error_bound: T,
}

/// The stacked plant ([`PlantTables`]); matrices row-major.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct OismPlantT<T> {
    /// State offsets (N+1).
    pub x_offsets: *const usize,
    /// Output offsets (N+1).
    pub y_offsets: *const usize,
    /// N+1.
    pub offsets_len: usize,
    /// A_a, concatenated.
    pub a_blocks: *const T,
    /// Σ n_a².
    pub a_blocks_len: usize,
    /// C_a, concatenated.
    pub c_blocks: *const T,
    /// Σ p_a n_a.
    pub c_blocks_len: usize,
    /// B, n̄×m.
    pub b: *const T,
    /// n̄·m.
    pub b_len: usize,
    /// G, m×p̄.
    pub g: *const T,
    /// m·p̄.
    pub g_len: usize,
    /// G C, m×n̄.
    pub gc: *const T,
    /// m·n̄.
    pub gc_len: usize,
    /// G C A, m×n̄.
    pub gca: *const T,
    /// m·n̄.
    pub gca_len: usize,
    /// C B, p̄×m.
    pub cb: *const T,
    /// p̄·m.
    pub cb_len: usize,
    /// Ã B, n̄×m.
    pub atb: *const T,
    /// n̄·m.
    pub atb_len: usize,
}

/// The finite-time observer ([`ObserverTables`]).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct OismObserverT<T> {
    /// L, n̄×p̄.
    pub l_gain: *const T,
    /// n̄·p̄.
    pub l_gain_len: usize,
    /// J, n̄×m.
    pub hold: *const T,
    /// n̄·m.
    pub hold_len: usize,
    /// Taylor order of the exact prior update (when `e_delta` is empty).
    pub taylor: usize,
    /// e^{Ã dt} − I, n̄×n̄ (or NULL, 0: the update runs by Horner on the plant's blocks).
    pub e_delta: *const T,
    /// n̄² or 0.
    pub e_delta_len: usize,
    /// Γ = ∫_0^dt e^{Ã s} ds, n̄×n̄ (or NULL, 0).
    pub gamma: *const T,
    /// n̄² or 0.
    pub gamma_len: usize,
    /// Φ − I, Φ = e^{Ã dt} − Γ L C, n̄×n̄ (or NULL, 0).
    pub phi_delta: *const T,
    /// n̄² or 0.
    pub phi_delta_len: usize,
    /// The windows (at most [`OISM_MAX_WINDOWS`]).
    pub windows: *const OismWindowT<T>,
    /// Number of windows.
    pub windows_len: usize,
    /// Every window's N_j blocks.
    pub window_blocks: *const T,
    /// Σ S_i n̄ p̄.
    pub window_blocks_len: usize,
    /// b(t).
    pub bound: OismProfileT<T>,
}

/// A controller ([`Tables`]), as `oism export --c` prints it.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct OismTablesT<T> {
    /// n̄.
    pub n: usize,
    /// m.
    pub m: usize,
    /// p̄.
    pub p: usize,
    /// Sample time (s).
    pub dt: T,
    /// Horizon (s).
    pub horizon: T,
    /// Gain schedule, width m(n̄+1).
    pub schedule: OismTableT<T>,
    /// Known input d(t), width n̄.
    pub d: OismTableT<T>,
    /// β(t).
    pub beta: OismProfileT<T>,
    /// β(t) after a fall-back (kind `OISM_PROFILE_NONE`: β).
    pub beta_fallback: OismProfileT<T>,
    /// The law of u1.
    pub switching: OismSwitchingT<T>,
    /// Divergence threshold.
    pub divergence_limit: T,
    /// The plant.
    pub plant: OismPlantT<T>,
    /// The observer.
    pub observer: OismObserverT<T>,
}

/// The f64 tables.
pub type OismTables = OismTablesT<f64>;
/// The f32 tables.
pub type OismTablesF32 = OismTablesT<f32>;

/// A slice from C's pointer and length (NULL with 0 is empty; NULL with more is an error).
///
/// # Safety
/// A non-NULL `ptr` must point to `len` initialised, aligned values that outlive `'a` and are
/// not written while borrowed.
unsafe fn view<'a, U>(ptr: *const U, len: usize) -> Result<&'a [U], OismStatus> {
    if len == 0 {
        return Ok(&[]);
    }
    if ptr.is_null() {
        return Err(OismStatus::OismErrNull);
    }
    // SAFETY: non-NULL, and the caller guarantees `len` valid values that outlive 'a.
    Ok(unsafe { slice::from_raw_parts(ptr, len) })
}

/// # Safety
/// As [`view`], for the table's two arrays.
unsafe fn table<'a, T>(t: &OismTableT<T>) -> Result<TableView<'a, T>, OismStatus>
where
    T: Copy,
{
    Ok(TableView {
        t0: t.t0,
        h: t.h,
        rows: t.rows,
        width: t.width,
        // SAFETY: forwarded to the caller (the arrays of a C table).
        values: unsafe { view(t.values, t.values_len)? },
        // SAFETY: as above.
        slopes: unsafe { view(t.slopes, t.slopes_len)? },
    })
}

/// # Safety
/// As [`view`], for a table profile's arrays.
unsafe fn profile<'a, T: Copy>(
    p: &OismProfileT<T>,
) -> Result<Option<ProfileView<'a, T>>, OismStatus> {
    Ok(match p.kind {
        OISM_PROFILE_NONE => None,
        OISM_PROFILE_CONSTANT => Some(ProfileView::Constant(p.c0)),
        OISM_PROFILE_EXP => Some(ProfileView::Exp {
            c0: p.c0,
            c1: p.c1,
            rate: p.rate,
        }),
        // SAFETY: forwarded to the caller.
        OISM_PROFILE_TABLE => Some(ProfileView::Table(unsafe { table(&p.table)? })),
        _ => return Err(OismStatus::OismErrTables),
    })
}

/// The windows copied into Rust's layout (at most [`OISM_MAX_WINDOWS`]).
struct Windows<T> {
    w: [WindowTable<T>; OISM_MAX_WINDOWS],
    len: usize,
}

impl<T: Real> Windows<T> {
    fn of(src: &[OismWindowT<T>]) -> Result<Self, OismStatus> {
        if src.len() > OISM_MAX_WINDOWS {
            return Err(OismStatus::OismErrTables);
        }
        let empty = WindowTable {
            window: 0,
            spacing: 0,
            points: 0,
            residual_tol: T::ZERO,
            error_bound: T::ZERO,
        };
        let mut w = [empty; OISM_MAX_WINDOWS];
        for (d, s) in w.iter_mut().zip(src) {
            *d = WindowTable {
                window: s.window,
                spacing: s.spacing,
                points: s.points,
                residual_tol: s.residual_tol,
                error_bound: s.error_bound,
            };
        }
        Ok(Windows { w, len: src.len() })
    }
}

/// Builds the Rust tables over C's arrays (not validated here).
///
/// # Safety
/// Every pointer of `c` with its length as [`view`] requires.
unsafe fn tables<'a, T: Real>(
    c: &'a OismTablesT<T>,
    windows: &'a Windows<T>,
) -> Result<Tables<'a, T>, OismStatus> {
    let (pl, ob) = (&c.plant, &c.observer);
    // SAFETY: each `view`/`table`/`profile` below reads arrays of `c`, which the caller
    // guarantees.
    unsafe {
        Ok(Tables {
            n: c.n,
            m: c.m,
            p: c.p,
            dt: c.dt,
            horizon: c.horizon,
            schedule: table(&c.schedule)?,
            d: table(&c.d)?,
            beta: profile(&c.beta)?.ok_or(OismStatus::OismErrTables)?,
            beta_fallback: profile(&c.beta_fallback)?,
            switching: match c.switching.kind {
                OISM_SWITCHING_UNIT => SwitchingLaw::Unit,
                OISM_SWITCHING_BOUNDARY_LAYER => SwitchingLaw::BoundaryLayer {
                    width: c.switching.width,
                },
                _ => return Err(OismStatus::OismErrTables),
            },
            divergence_limit: c.divergence_limit,
            plant: PlantTables {
                x_offsets: view(pl.x_offsets, pl.offsets_len)?,
                y_offsets: view(pl.y_offsets, pl.offsets_len)?,
                a_blocks: view(pl.a_blocks, pl.a_blocks_len)?,
                c_blocks: view(pl.c_blocks, pl.c_blocks_len)?,
                b: view(pl.b, pl.b_len)?,
                g: view(pl.g, pl.g_len)?,
                gc: view(pl.gc, pl.gc_len)?,
                gca: view(pl.gca, pl.gca_len)?,
                cb: view(pl.cb, pl.cb_len)?,
                atb: view(pl.atb, pl.atb_len)?,
            },
            observer: ObserverTables {
                l_gain: view(ob.l_gain, ob.l_gain_len)?,
                hold: view(ob.hold, ob.hold_len)?,
                taylor: ob.taylor,
                e_delta: view(ob.e_delta, ob.e_delta_len)?,
                gamma: view(ob.gamma, ob.gamma_len)?,
                phi_delta: view(ob.phi_delta, ob.phi_delta_len)?,
                windows: &windows.w[..windows.len],
                window_blocks: view(ob.window_blocks, ob.window_blocks_len)?,
                bound: profile(&ob.bound)?.ok_or(OismStatus::OismErrTables)?,
            },
        })
    }
}

/// What the storage's header holds: the core state (its scalars follow the header) and what
/// it was started with.
struct Header<T: 'static> {
    magic: u64,
    tables: usize,
    storage: usize,
    state: State<'static, T>,
}

const MAGIC: u64 = 0x6f69_736d_5f73_7431; // "oism_st1"

const _: () = assert!(size_of::<Header<f64>>() <= OISM_STATE_HEADER_BYTES);
const _: () = assert!(size_of::<Header<f32>>() <= OISM_STATE_HEADER_BYTES);

/// Scalars of storage: the header then the core state.
fn scalars_needed<T: Real>(t: &Tables<'_, T>) -> usize {
    OISM_STATE_HEADER_BYTES / size_of::<T>() + t.state_len()
}

fn status(e: StepError) -> OismStatus {
    match e {
        StepError::Length { name: "state", .. } => OismStatus::OismErrState,
        StepError::Length {
            name: "y" | "y0" | "x_tilde0" | "u_out",
            ..
        } => OismStatus::OismErrNull,
        StepError::NotFinite {
            name: "y" | "y0" | "x_tilde0",
            ..
        } => OismStatus::OismErrNotFinite,
        StepError::Divergence { .. } => OismStatus::OismErrDivergence,
        _ => OismStatus::OismErrTables,
    }
}

/// # Safety
/// `tables` NULL or valid; its arrays valid (see [`view`]).
unsafe fn len_of<T: Real>(tables: *const OismTablesT<T>) -> usize {
    if tables.is_null() {
        return 0;
    }
    // SAFETY: non-NULL; the caller guarantees a valid OismTables.
    let c = unsafe { &*tables };
    // SAFETY: the caller guarantees the windows array.
    let Ok(w) = unsafe { view(c.observer.windows, c.observer.windows_len) }.and_then(Windows::of)
    else {
        return 0;
    };
    // SAFETY: as above, for the arrays it points to.
    match unsafe { self::tables(c, &w) } {
        Ok(t) if t.validate().is_ok() => scalars_needed(&t),
        _ => 0,
    }
}

/// # Safety
/// See [`oism_init`].
unsafe fn init<T: Real>(
    tables: *const OismTablesT<T>,
    storage: *mut T,
    storage_len: usize,
    y0: *const T,
    x_tilde0: *const T,
) -> OismStatus {
    if tables.is_null() || storage.is_null() || y0.is_null() {
        return OismStatus::OismErrNull;
    }
    // SAFETY: non-NULL; the caller guarantees a valid OismTables that outlives the state.
    let c: &'static OismTablesT<T> = unsafe { &*tables };
    // SAFETY: the caller guarantees the windows array.
    let w = match unsafe { view(c.observer.windows, c.observer.windows_len) }.and_then(Windows::of)
    {
        Ok(w) => w,
        Err(e) => return e,
    };
    // SAFETY: the caller guarantees the arrays of the tables.
    let t = match unsafe { self::tables(c, &w) } {
        Ok(t) => t,
        Err(e) => return e,
    };
    if let Err(e) = t.validate() {
        return status(e);
    }
    let need = scalars_needed(&t);
    if storage_len < need {
        return OismStatus::OismErrStorage;
    }
    let head = OISM_STATE_HEADER_BYTES / size_of::<T>();
    // SAFETY: the caller guarantees `storage_len` writable scalars at `storage`, for as long as
    // the state is used and at this address; the header bytes and the scalars after them do
    // not overlap, and nothing else refers to them.
    let scalars: &'static mut [T] =
        unsafe { slice::from_raw_parts_mut(storage.add(head), storage_len - head) };
    // SAFETY: y0 is non-NULL with p̄ values (the caller's contract).
    let y0 = unsafe { slice::from_raw_parts(y0, t.p) };
    let xt0 = if x_tilde0.is_null() {
        None
    } else {
        // SAFETY: non-NULL with n̄ values (the caller's contract).
        Some(unsafe { slice::from_raw_parts(x_tilde0, t.n) })
    };
    let state = match State::new(&t, scalars, y0, xt0) {
        Ok(s) => s,
        Err(e) => return status(e),
    };
    let h = Header {
        magic: MAGIC,
        tables: tables as usize,
        storage: storage as usize,
        state,
    };
    // SAFETY: the first OISM_STATE_HEADER_BYTES of the storage are the caller's and hold at
    // least a Header (asserted at compile time); the write is unaligned-safe.
    unsafe { core::ptr::write_unaligned(storage as *mut Header<T>, h) };
    OismStatus::OismOk
}

/// # Safety
/// See [`oism_step`].
unsafe fn step<T: Real>(
    tables: *const OismTablesT<T>,
    storage: *mut T,
    storage_len: usize,
    k: usize,
    y: *const T,
    u: *mut T,
) -> OismStatus {
    if tables.is_null() || storage.is_null() || y.is_null() || u.is_null() {
        return OismStatus::OismErrNull;
    }
    let head = OISM_STATE_HEADER_BYTES / size_of::<T>();
    if storage_len < head {
        return OismStatus::OismErrStorage;
    }
    let hp = storage as *mut Header<T>;
    // SAFETY: the storage has at least the header's bytes (checked above); the magic word is
    // a plain u64 at its start, read unaligned.
    let magic = unsafe { core::ptr::read_unaligned(core::ptr::addr_of!((*hp).magic)) };
    // SAFETY: as above, two plain usize fields.
    let (ta, sa) = unsafe {
        (
            core::ptr::read_unaligned(core::ptr::addr_of!((*hp).tables)),
            core::ptr::read_unaligned(core::ptr::addr_of!((*hp).storage)),
        )
    };
    if magic != MAGIC || ta != tables as usize || sa != storage as usize {
        return OismStatus::OismErrState;
    }
    // SAFETY: the header was written by `init` for these tables at this address (checked);
    // reading it moves the state out, and it is written back before returning.
    let mut h: Header<T> = unsafe { core::ptr::read_unaligned(hp) };
    // SAFETY: the same tables that `init` validated (same address; C's static const data).
    let c = unsafe { &*tables };
    // SAFETY: as above.
    let w = match unsafe { view(c.observer.windows, c.observer.windows_len) }.and_then(Windows::of)
    {
        Ok(w) => w,
        Err(e) => return e,
    };
    // SAFETY: as above.
    let t = match unsafe { self::tables(c, &w) } {
        Ok(t) => t,
        Err(e) => return e,
    };
    // SAFETY: y has p̄ values and u room for m (the caller's contract); they do not overlap
    // the storage.
    let (y, u) = unsafe {
        (
            slice::from_raw_parts(y, t.p),
            slice::from_raw_parts_mut(u, t.m),
        )
    };
    let r = t.step(&mut h.state, k, y, u);
    if matches!(r, Err(StepError::Divergence { .. })) {
        h.magic = 0; // a diverged state is refused until oism_init again
    }
    // SAFETY: writes the header back where it was read.
    unsafe { core::ptr::write_unaligned(hp, h) };
    match r {
        Ok(()) => OismStatus::OismOk,
        Err(e) => status(e),
    }
}

/// # Safety
/// `tables` valid (or NULL: returns 0); `out` has room for n̄ values.
unsafe fn known_input<T: Real>(tables: *const OismTablesT<T>, t: T, out: *mut T) -> OismStatus {
    if tables.is_null() || out.is_null() {
        return OismStatus::OismErrNull;
    }
    // SAFETY: non-NULL, a valid OismTables (the caller's contract).
    let c = unsafe { &*tables };
    // SAFETY: the d table's arrays (the caller's contract).
    let d = match unsafe { table(&c.d) } {
        Ok(d) => d,
        Err(e) => return e,
    };
    if d.width != c.n || d.rows == 0 || d.values.len() != d.rows * d.width {
        return OismStatus::OismErrTables;
    }
    if d.is_hermite() && d.slopes.len() != d.values.len() {
        return OismStatus::OismErrTables;
    }
    // SAFETY: room for n̄ values (the caller's contract).
    let out = unsafe { slice::from_raw_parts_mut(out, c.n) };
    d.eval_into(t, out);
    OismStatus::OismOk
}

/// Scalars of storage that `tables` needs (f64: the header and the state), or 0 if the
/// tables do not validate (or are NULL).
///
/// # Safety
/// `tables` is NULL or points to a valid tables struct whose every pointer has its length of
/// values.
#[no_mangle]
pub unsafe extern "C" fn oism_state_len(tables: *const OismTables) -> usize {
    // SAFETY: forwarded to the caller.
    unsafe { len_of::<f64>(tables) }
}

/// Validates `tables` (f64) and starts the state in `storage` (`storage_len` scalars, at
/// least `oism_state_len(tables)`) for the first output `y0` (p̄) and the estimate
/// `x_tilde0` of x(0) (n̄; NULL = zero).
///
/// # Safety
/// `tables` points to a valid tables struct (its arrays with their lengths) that outlives the
/// state; `storage` to `storage_len` writable scalars used by nothing else while the state is;
/// `y0` to p̄ values, `x_tilde0` to n̄ or NULL.
#[no_mangle]
pub unsafe extern "C" fn oism_init(
    tables: *const OismTables,
    storage: *mut f64,
    storage_len: usize,
    y0: *const f64,
    x_tilde0: *const f64,
) -> OismStatus {
    // SAFETY: forwarded to the caller.
    unsafe { init::<f64>(tables, storage, storage_len, y0, x_tilde0) }
}

/// One sample k (f64; `t = k·dt`): reads `y` (p̄), writes `u` (m) to hold until the next
/// sample. `tables` and `storage` must be the ones given to `oism_init`.
///
/// # Safety
/// As for `oism_init`; `y` points to p̄ values and `u` to room for m.
#[no_mangle]
pub unsafe extern "C" fn oism_step(
    tables: *const OismTables,
    storage: *mut f64,
    storage_len: usize,
    k: usize,
    y: *const f64,
    u: *mut f64,
) -> OismStatus {
    // SAFETY: forwarded to the caller.
    unsafe { step::<f64>(tables, storage, storage_len, k, y, u) }
}

/// The known input d(t) (n̄, f64) of the tables, interpolated as the step does.
///
/// # Safety
/// `tables` valid (see `oism_init`); `out` has room for n̄ values.
#[no_mangle]
pub unsafe extern "C" fn oism_known_input(
    tables: *const OismTables,
    t: f64,
    out: *mut f64,
) -> OismStatus {
    // SAFETY: forwarded to the caller.
    unsafe { known_input::<f64>(tables, t, out) }
}

/// Scalars of storage that `tables` needs (f32: the header and the state), or 0 if the
/// tables do not validate (or are NULL).
///
/// # Safety
/// `tables` is NULL or points to a valid tables struct whose every pointer has its length of
/// values.
#[no_mangle]
pub unsafe extern "C" fn oism_state_len_f32(tables: *const OismTablesF32) -> usize {
    // SAFETY: forwarded to the caller.
    unsafe { len_of::<f32>(tables) }
}

/// Validates `tables` (f32) and starts the state in `storage` (`storage_len` scalars, at
/// least `oism_state_len_f32(tables)`) for the first output `y0` (p̄) and the estimate
/// `x_tilde0` of x(0) (n̄; NULL = zero).
///
/// # Safety
/// `tables` points to a valid tables struct (its arrays with their lengths) that outlives the
/// state; `storage` to `storage_len` writable scalars used by nothing else while the state is;
/// `y0` to p̄ values, `x_tilde0` to n̄ or NULL.
#[no_mangle]
pub unsafe extern "C" fn oism_init_f32(
    tables: *const OismTablesF32,
    storage: *mut f32,
    storage_len: usize,
    y0: *const f32,
    x_tilde0: *const f32,
) -> OismStatus {
    // SAFETY: forwarded to the caller.
    unsafe { init::<f32>(tables, storage, storage_len, y0, x_tilde0) }
}

/// One sample k (f32; `t = k·dt`): reads `y` (p̄), writes `u` (m) to hold until the next
/// sample. `tables` and `storage` must be the ones given to `oism_init_f32`.
///
/// # Safety
/// As for `oism_init_f32`; `y` points to p̄ values and `u` to room for m.
#[no_mangle]
pub unsafe extern "C" fn oism_step_f32(
    tables: *const OismTablesF32,
    storage: *mut f32,
    storage_len: usize,
    k: usize,
    y: *const f32,
    u: *mut f32,
) -> OismStatus {
    // SAFETY: forwarded to the caller.
    unsafe { step::<f32>(tables, storage, storage_len, k, y, u) }
}

/// The known input d(t) (n̄, f32) of the tables, interpolated as the step does.
///
/// # Safety
/// `tables` valid (see `oism_init_f32`); `out` has room for n̄ values.
#[no_mangle]
pub unsafe extern "C" fn oism_known_input_f32(
    tables: *const OismTablesF32,
    t: f32,
    out: *mut f32,
) -> OismStatus {
    // SAFETY: forwarded to the caller.
    unsafe { known_input::<f32>(tables, t, out) }
}

/// The name of a status (`"OISM_OK"`, …), a static NUL-terminated string.
#[no_mangle]
pub extern "C" fn oism_status_name(status: i32) -> *const core::ffi::c_char {
    let s: &'static [u8] = match status {
        0 => b"OISM_OK: success\0",
        1 => b"OISM_ERR_NULL: a NULL pointer\0",
        2 => b"OISM_ERR_TABLES: the tables do not validate\0",
        3 => b"OISM_ERR_STORAGE: storage shorter than oism_state_len(tables)\0",
        4 => b"OISM_ERR_NOT_FINITE: a NaN or infinite input\0",
        5 => b"OISM_ERR_DIVERGENCE: the loop diverged (start it again)\0",
        6 => {
            b"OISM_ERR_STATE: storage not started by oism_init with these tables at this address\0"
        }
        _ => b"unknown oism status\0",
    };
    s.as_ptr().cast()
}

#[cfg(not(feature = "std"))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    // The step does not panic on tables that validate; a bare-metal build needs a handler.
    loop {}
}
