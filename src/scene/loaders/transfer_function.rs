//! Transfer functions from JSON files.
//!
//! Three forms are accepted:
//!
//! - a list of `[scalar, r, g, b, a]` control points, as in the shared data's `tf/*.json`:
//!   `a` is the opacity per **1.0 world unit**, linear between points
//!   ([`TransferFunction::from_opacity`] with `unit_distance = 1`);
//! - an object `{ "unit_distance": u, "points": [[scalar, r, g, b, a], ...] }`: the same, with
//!   the opacities referring to `u` world units (`unit_distance` is optional, default 1);
//! - an object `{ "extinction": [[scalar, r, g, b, σ], ...] }`: σ is the extinction per world
//!   unit, linear between points ([`TransferFunction::from_extinction`]); `"inf"` (a string)
//!   stands for an opaque point.
//!
//! Objects may also carry `"name"` and `"description"` strings; any other key is an error, so
//! that a misspelt `"unit_distnace"` is not silently ignored. Scalars are in the data's own
//! units (Hounsfield for CT).

use std::path::Path;

use serde_json::Value;

use super::common::ParseError;
use crate::error::{Error, Result};
use crate::scene::transfer_function::{ControlPoint, TransferFunction};

/// The largest transfer-function file read (1 MiB): far more than any control-point list needs.
const MAX_FILE_BYTES: u64 = 1 << 20;

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

/// Reads `[scalar, r, g, b, x]` rows; `x` may be the string `"inf"` when `allow_inf`.
fn rows(value: &Value, what: &str, allow_inf: bool) -> std::result::Result<Vec<(f64, [f64; 3], f64)>, String> {
    let list = value.as_array().ok_or_else(|| format!("`{what}` must be a list of points, not {}", kind(value)))?;
    if list.is_empty() {
        return Err(format!("`{what}` has no control points"));
    }
    let last = if allow_inf { "sigma" } else { "a" };
    list.iter()
        .enumerate()
        .map(|(i, p)| {
            let numbers = p
                .as_array()
                .ok_or_else(|| format!("point {i} is {}; expected a list [scalar, r, g, b, {last}]", kind(p)))?;
            if numbers.len() != 5 {
                return Err(format!("point {i} has {} numbers; expected 5: [scalar, r, g, b, {last}]", numbers.len()));
            }
            let mut out = [0.0f64; 5];
            for (j, (slot, n)) in out.iter_mut().zip(numbers).enumerate() {
                *slot = match n {
                    Value::Number(x) => {
                        x.as_f64().ok_or_else(|| format!("point {i}, entry {j}: {x} is not a number"))?
                    }
                    Value::String(s)
                        if allow_inf && j == 4 && matches!(s.as_str(), "inf" | "infinity" | "Infinity") =>
                    {
                        f64::INFINITY
                    }
                    other => return Err(format!("point {i}, entry {j} is {}; expected a number", kind(other))),
                };
            }
            Ok((out[0], [out[1], out[2], out[3]], out[4]))
        })
        .collect()
}

/// Parses the text of a transfer-function file (any of the three forms above).
pub fn parse_transfer_function(text: &str) -> std::result::Result<TransferFunction, ParseError> {
    let value: Value = serde_json::from_str(text).map_err(|e| ParseError(format!("not valid JSON: {e}")))?;
    let invalid = |e: Error| match e {
        Error::InvalidTransferFunction(m) => ParseError(m),
        other => ParseError(other.to_string()),
    };
    match &value {
        Value::Array(_) => {
            let points = rows(&value, "points", false)?;
            TransferFunction::from_opacity(&points, 1.0).map_err(invalid)
        }
        Value::Object(map) => {
            if let Some(key) = map
                .keys()
                .find(|k| !matches!(k.as_str(), "points" | "unit_distance" | "extinction" | "name" | "description"))
            {
                return Err(ParseError(format!(
                    "unknown key `{key}` (known: points, unit_distance, extinction, name, description)"
                )));
            }
            match (map.get("points"), map.get("extinction")) {
                (Some(_), Some(_)) => {
                    Err(ParseError("give either `points` (opacities) or `extinction`, not both".into()))
                }
                (None, None) => Err(ParseError("an object needs `points` (opacities) or `extinction`".into())),
                (Some(p), None) => {
                    let unit_distance = match map.get("unit_distance") {
                        None => 1.0,
                        Some(Value::Number(n)) => n.as_f64().unwrap_or(f64::NAN),
                        Some(other) => {
                            return Err(ParseError(format!("`unit_distance` must be a number, not {}", kind(other))))
                        }
                    };
                    let points = rows(p, "points", false)?;
                    TransferFunction::from_opacity(&points, unit_distance).map_err(invalid)
                }
                (None, Some(e)) => {
                    if map.contains_key("unit_distance") {
                        return Err(ParseError(
                            "`unit_distance` applies to opacities (`points`), not to `extinction`".into(),
                        ));
                    }
                    let points = rows(e, "extinction", true)?
                        .into_iter()
                        .map(|(value, color, extinction)| ControlPoint { value, color, extinction })
                        .collect();
                    TransferFunction::from_extinction(points).map_err(invalid)
                }
            }
        }
        other => {
            Err(ParseError(format!("expected a list of [scalar, r, g, b, a] points or an object, not {}", kind(other))))
        }
    }
}

/// Loads a transfer-function file; every problem is reported with the file's path.
pub fn load_transfer_function(path: impl AsRef<Path>) -> Result<TransferFunction> {
    let path = path.as_ref();
    let err = |problem: String| Error::TransferFunctionFile { path: path.to_path_buf(), problem };
    let len = std::fs::metadata(path).map_err(|e| err(format!("cannot be read: {e}")))?.len();
    if len > MAX_FILE_BYTES {
        return Err(err(format!("{len} bytes is too large for a transfer-function file (at most {MAX_FILE_BYTES})")));
    }
    let bytes = std::fs::read(path).map_err(|e| err(format!("cannot be read: {e}")))?;
    let text = String::from_utf8(bytes)
        .map_err(|e| err(format!("not UTF-8 text (invalid byte at offset {})", e.utf8_error().valid_up_to())))?;
    parse_transfer_function(&text).map_err(|e| err(e.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::transfer_function::Interpolation;

    #[test]
    fn three_forms() {
        let tf = parse_transfer_function("[[0, 0,0,0, 0], [10, 1,1,1, 1]]").unwrap();
        assert_eq!(tf.interpolation(), Interpolation::Opacity { unit_distance: 1.0 });
        assert_eq!(tf.extinction_at(10.0), f64::INFINITY);
        let tf = parse_transfer_function(r#"{"unit_distance": 2, "points": [[0, 1,1,1, 0.5]]}"#).unwrap();
        assert!((tf.extinction_at(0.0) - std::f64::consts::LN_2 / 2.0).abs() < 1e-15);
        let tf = parse_transfer_function(r#"{"name": "x", "extinction": [[0, 1,0,0, 2], [1, 1,0,0, "inf"]]}"#).unwrap();
        assert_eq!(tf.interpolation(), Interpolation::Extinction);
        assert_eq!(tf.extinction_at(0.5), f64::INFINITY);
    }

    #[test]
    fn refusals_say_why() {
        let cases = [
            ("[[0,0,0,0,0]", "not valid JSON"),
            ("[]", "no control points"),
            ("[[0,0,0,0]]", "point 0 has 4 numbers"),
            ("[[0,0,0,0,1.5]]", "opacity 1.5"),
            ("[[1,0,0,0,0],[0,0,0,0,0]]", "must not decrease"),
            ("[[0,0,0,0,\"a\"]]", "entry 4 is a string"),
            ("{\"points\": [[0,0,0,0,0]], \"unit_distnace\": 2}", "unknown key `unit_distnace`"),
            ("{\"points\": [[0,0,0,0,0]], \"unit_distance\": 0}", "unit distance 0"),
            ("{\"extinction\": [[0,0,0,0,-1]]}", "extinction -1"),
            ("{}", "needs `points`"),
            ("7", "not a number"),
        ];
        for (text, want) in cases {
            let e = parse_transfer_function(text).unwrap_err().0;
            assert!(e.contains(want), "{text}: `{e}` does not mention `{want}`");
        }
    }
}
