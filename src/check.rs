//! Range checks for configuration values: one rule per kind of value, and
//! an error that names the section, the field, the value and what is allowed.

use std::fmt::Display;

use crate::error::{Error, Result};

/// A value as a person reads it: `1e-300`, not three hundred digits (Rust
/// prints floats in full).
pub fn shown(v: impl Display) -> String {
    let s = v.to_string();
    match s.parse::<f64>() {
        Ok(x) if s.len() > 16 && x.is_finite() => format!("{x:e}"),
        _ => s,
    }
}

fn refuse(section: &str, field: &str, value: impl Display, allowed: &str) -> Error {
    Error::Config(format!("[{section}] {field} = {}: {allowed}", shown(value)))
}

/// `lo <= v <= hi`, and not NaN.
pub fn range<T: PartialOrd + Display>(section: &str, field: &str, v: T, lo: T, hi: T) -> Result<()> {
    if v >= lo && v <= hi {
        Ok(())
    } else {
        Err(refuse(
            section,
            field,
            &v,
            &format!("must be in [{}, {}]", shown(lo), shown(hi)),
        ))
    }
}

/// A finite number greater than zero (shown as given: an f32 as an f32).
pub fn positive<T: Copy + Into<f64> + Display>(section: &str, field: &str, value: T) -> Result<()> {
    let v: f64 = value.into();
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(refuse(section, field, value, "must be finite and greater than 0"))
    }
}

/// A finite number, zero or more.
pub fn non_negative<T: Copy + Into<f64> + Display>(section: &str, field: &str, value: T) -> Result<()> {
    let v: f64 = value.into();
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(refuse(section, field, value, "must be finite and at least 0"))
    }
}

/// A finite number.
pub fn finite<T: Copy + Into<f64> + Display>(section: &str, field: &str, value: T) -> Result<()> {
    let v: f64 = value.into();
    if v.is_finite() {
        Ok(())
    } else {
        Err(refuse(section, field, value, "must be finite"))
    }
}

/// `lo <= hi` for two fields of one section.
pub fn ordered<T: PartialOrd + Display>(section: &str, lo_field: &str, lo: T, hi_field: &str, hi: T) -> Result<()> {
    if lo <= hi {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "[{section}] {lo_field} = {} exceeds {hi_field} = {}: {lo_field} must be at most {hi_field}",
            shown(lo),
            shown(hi)
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_rule_names_section_field_and_bound() {
        let e = range("soil.ransac", "hypotheses", 0u32, 1, 65_536)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("[soil.ransac] hypotheses = 0") && e.contains("[1, 65536]"),
            "{e}"
        );
        let e = positive("a", "b", -1e-300).unwrap_err().to_string();
        assert!(e.contains("b = -1e-300: must be finite"), "{e}");
        assert_eq!(
            (shown(0.02), shown(4294967295u32), shown(f64::NAN)),
            ("0.02".into(), "4294967295".into(), "NaN".into())
        );
        assert!(range("a", "b", 1u32, 1, 2).is_ok() && range("a", "b", 2u32, 1, 2).is_ok());
        assert!(range("a", "b", 3u32, 1, 2).is_err() && range("a", "b", f32::NAN, 0.0, 1.0).is_err());
        assert!(positive("a", "b", 0.0).is_err() && positive("a", "b", f64::INFINITY).is_err());
        assert!(positive("a", "b", 1e-9).is_ok());
        assert!(non_negative("a", "b", 0.0).is_ok() && non_negative("a", "b", -1e-9).is_err());
        assert!(non_negative("a", "b", f64::NAN).is_err() && finite("a", "b", f64::NAN).is_err());
        assert!(finite("a", "b", -3.0).is_ok());
        let e = ordered("cluster", "min_size", 5, "max_size", 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("[cluster] min_size = 5 exceeds max_size = 4"), "{e}");
        assert!(ordered("cluster", "min_size", 4, "max_size", 4).is_ok());
    }
}
