//! Floating-point literals that read back to the same bits: Rust's shortest round-trip text
//! (`{:?}`, with `f64::INFINITY` for ∞) and C99 hexadecimal floats (`%a`-style, exact by
//! construction).

/// The scalar of an export.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// `f64` / `double`.
    F64,
    /// `f32` / `float` (values rounded to nearest once, at export).
    F32,
}

impl Precision {
    /// The Rust type name.
    pub fn rust(self) -> &'static str {
        match self {
            Precision::F64 => "f64",
            Precision::F32 => "f32",
        }
    }
    /// The C type name.
    pub fn c(self) -> &'static str {
        match self {
            Precision::F64 => "double",
            Precision::F32 => "float",
        }
    }
    /// Bytes of one scalar.
    pub fn bytes(self) -> usize {
        match self {
            Precision::F64 => 8,
            Precision::F32 => 4,
        }
    }
    /// `v` rounded to this precision (exact for f64).
    pub fn round(self, v: f64) -> f64 {
        match self {
            Precision::F64 => v,
            Precision::F32 => v as f32 as f64,
        }
    }
}

/// A Rust literal of `v` at `prec` (the shortest text that reads back to the same value).
pub fn rust(v: f64, prec: Precision) -> String {
    let ty = prec.rust();
    if v.is_infinite() {
        return format!("{}{ty}::INFINITY", if v < 0.0 { "-" } else { "" });
    }
    if v.is_nan() {
        return format!("{ty}::NAN");
    }
    match prec {
        Precision::F64 => format!("{v:?}"),
        Precision::F32 => format!("{:?}", v as f32),
    }
}

/// A C99 literal of `v` at `prec`: a hexadecimal float (`0x1.8p+1`), exact; `INFINITY` (from
/// `<math.h>`) for ∞; an `f` suffix for float.
pub fn c(v: f64, prec: Precision) -> String {
    let v = prec.round(v);
    let suffix = if prec == Precision::F32 { "f" } else { "" };
    if v.is_infinite() {
        return format!("{}INFINITY", if v < 0.0 { "-" } else { "" });
    }
    if v.is_nan() {
        return "NAN".into();
    }
    format!("{}{suffix}", hex(v))
}

/// `%a`-style text of a finite f64: `[-]0x1.<hex>p<±e>` (normal), `[-]0x0.<hex>p-1022`
/// (subnormal), `0x0p+0` (zero), trailing zero digits dropped.
pub fn hex(v: f64) -> String {
    let bits = v.to_bits();
    let sign = if bits >> 63 == 1 { "-" } else { "" };
    let exp = ((bits >> 52) & 0x7ff) as i64;
    let frac = bits & ((1u64 << 52) - 1);
    if exp == 0 && frac == 0 {
        return format!("{sign}0x0p+0");
    }
    let (lead, e) = if exp == 0 {
        (0, -1022)
    } else {
        (1, exp - 1023)
    };
    let mut digits = format!("{frac:013x}");
    while digits.ends_with('0') {
        digits.pop();
    }
    let dot = if digits.is_empty() { "" } else { "." };
    format!("{sign}0x{lead}{dot}{digits}p{e:+}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads a hex float back (the inverse of [`hex`]) to prove it exact.
    fn parse_hex(s: &str) -> f64 {
        let (neg, s) = s.strip_prefix('-').map_or((false, s), |r| (true, r));
        let s = s.strip_prefix("0x").unwrap();
        let (mant, e) = s.split_once('p').unwrap();
        let e: i32 = e.parse().unwrap();
        let (int, fr) = mant.split_once('.').unwrap_or((mant, ""));
        let mut m = u64::from_str_radix(int, 16).unwrap() as f64;
        let mut scale = 1.0 / 16.0;
        for ch in fr.chars() {
            m += ch.to_digit(16).unwrap() as f64 * scale;
            scale /= 16.0;
        }
        let v = m * 2f64.powi(e.max(-1022)) * if e < -1022 { 2f64.powi(e + 1022) } else { 1.0 };
        if neg {
            -v
        } else {
            v
        }
    }

    #[test]
    fn literals_round_trip() {
        let xs = [
            0.0,
            -0.0,
            1.0,
            -1.5,
            0.1,
            1e-300,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            std::f64::consts::PI,
            1.3085131133589665,
        ];
        for &x in &xs {
            assert_eq!(
                rust(x, Precision::F64).parse::<f64>().unwrap().to_bits(),
                x.to_bits()
            );
            assert_eq!(parse_hex(&hex(x)).to_bits(), x.to_bits(), "{x} {}", hex(x));
            let f = x as f32;
            assert_eq!(
                rust(x, Precision::F32).parse::<f32>().unwrap().to_bits(),
                f.to_bits()
            );
        }
        assert_eq!(hex(1.0), "0x1p+0");
        assert_eq!(hex(-0.75), "-0x1.8p-1");
        assert_eq!(hex(5e-324), "0x0.0000000000001p-1022");
        assert_eq!(c(0.1, Precision::F32), format!("{}f", hex(0.1f32 as f64)));
        assert_eq!(rust(f64::INFINITY, Precision::F64), "f64::INFINITY");
        assert_eq!(c(f64::INFINITY, Precision::F64), "INFINITY");
    }
}
