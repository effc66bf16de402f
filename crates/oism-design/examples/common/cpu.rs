//! Shared by the timing examples (loop_scaling, tune_profile).

/// CPU seconds of this process, all threads (Linux `/proc/self/stat`; NaN elsewhere): with
/// the wall times, how much of the machine a phase got on a shared host.
pub fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok());
    match (ticks(11), ticks(12)) {
        (Some(u), Some(s)) => (u + s) / 100.0, // USER_HZ = 100 on Linux
        _ => f64::NAN,
    }
}
