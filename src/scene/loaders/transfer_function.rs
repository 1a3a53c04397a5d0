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
//!
//! # ParaView colour-map presets
//!
//! A file whose top level is an object with `RGBPoints`, or a list of such objects (what
//! ParaView's "Export presets" writes), is read as a ParaView preset ([`ParaViewPreset`]):
//!
//! - `RGBPoints`: `x, r, g, b` quadruples, the colour function;
//! - `Points` (optional): `x, opacity, midpoint, sharpness` quadruples, the opacity function,
//!   opacity per unit distance (ParaView keeps the unit distance in the display properties,
//!   not in the preset: here it is the scene's `unit_distance`, default 1). Only the default
//!   midpoint 0.5 and sharpness 0, which make the opacity linear between points, are accepted;
//!   other values are refused, naming the point;
//! - `ColorSpace`: `RGB` (or absent: VTK's default). vkdvr interpolates colours linearly in RGB,
//!   so `Diverging`, `Lab`, `CIELAB`, `HSV`, `Lab/CIEDE2000` and `Step` are refused rather than
//!   shown with other colours between the points than ParaView would show;
//! - `UseLogScale`, `UseAboveRangeColor`, `UseBelowRangeColor` set to true are refused, and a
//!   categorical map (`IndexedColors` without `RGBPoints`) too; `Name` is reported, and the
//!   other presentation keys ParaView writes (`NanColor`, `Creator`, `Annotations`, …) are ignored.
//!
//! Values are taken in data units as written (ParaView rescales a preset to the data range when
//! it applies one; vkdvr does not). A file holding several presets is refused with their names.

use std::path::Path;

use serde_json::Value;

use super::common::ParseError;
use crate::error::{Error, Result};
use crate::scene::transfer_function::{merge_color_and_opacity, ControlPoint, TransferFunction};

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

/// A ParaView colour-map preset: the colour function and, when the file has one, the opacity
/// function (see the module documentation for what is accepted).
#[derive(Debug, Clone, PartialEq)]
pub struct ParaViewPreset {
    /// The preset's `Name`, if any.
    pub name: Option<String>,
    /// `(value, [r, g, b])` from `RGBPoints`.
    pub color: Vec<(f64, [f64; 3])>,
    /// `(value, opacity)` from `Points`, if the file has them.
    pub opacity: Option<Vec<(f64, f64)>>,
}

impl ParaViewPreset {
    /// The transfer function of the preset's colours with `opacity` (value, opacity per
    /// `unit_distance`) or, when `None`, the preset's own `Points`.
    pub fn transfer_function(
        &self,
        opacity: Option<&[(f64, f64)]>,
        unit_distance: f64,
    ) -> std::result::Result<TransferFunction, ParseError> {
        match (opacity, &self.opacity) {
            (Some(o), None) => merge_color_and_opacity(&self.color, o, unit_distance, "RGBPoints", "opacity"),
            (None, Some(o)) => merge_color_and_opacity(&self.color, o, unit_distance, "RGBPoints", "Points"),
            (Some(_), Some(_)) => Err(Error::InvalidTransferFunction(
                "the preset has its own opacity `Points` and an opacity was given too: keep one of them".into(),
            )),
            (None, None) => Err(Error::InvalidTransferFunction(
                "the ParaView preset has no opacity `Points`: give the opacity in the scene file \
                 ([transfer_function] opacity = [[value, opacity], ...])"
                    .into(),
            )),
        }
        .map_err(invalid)
    }
}

/// What a transfer-function file holds.
#[derive(Debug, Clone, PartialEq)]
pub enum TransferFunctionFile {
    /// One of vkdvr's own forms: a complete transfer function.
    Points(TransferFunction),
    /// A ParaView colour-map preset (colour, and perhaps opacity).
    ParaView(ParaViewPreset),
}

fn invalid(e: Error) -> ParseError {
    match e {
        Error::InvalidTransferFunction(m) => ParseError(m),
        other => ParseError(other.to_string()),
    }
}

/// Whether a JSON value is a ParaView preset (an object with `RGBPoints` or `IndexedColors`,
/// or a list of objects).
fn is_paraview(value: &Value) -> bool {
    let preset =
        |v: &Value| v.as_object().is_some_and(|m| m.contains_key("RGBPoints") || m.contains_key("IndexedColors"));
    match value {
        Value::Array(list) => list.first().is_some_and(Value::is_object),
        other => preset(other),
    }
}

/// Reads a flat list of numbers in groups of four, naming the key and the point.
fn quads(map: &serde_json::Map<String, Value>, key: &str) -> std::result::Result<Vec<[f64; 4]>, String> {
    let Some(value) = map.get(key) else { return Err(format!("no `{key}`")) };
    let list = value.as_array().ok_or_else(|| format!("`{key}` must be a list of numbers, not {}", kind(value)))?;
    if list.is_empty() {
        return Err(format!("`{key}` is empty"));
    }
    if list.len() % 4 != 0 {
        return Err(format!("`{key}` has {} numbers, not a multiple of 4", list.len()));
    }
    list.chunks(4)
        .enumerate()
        .map(|(i, chunk)| {
            let mut out = [0.0; 4];
            for (j, (slot, n)) in out.iter_mut().zip(chunk).enumerate() {
                *slot = n
                    .as_f64()
                    .ok_or_else(|| format!("{key} point {i}: entry {j} is {}; expected a number", kind(n)))?;
            }
            Ok(out)
        })
        .collect()
}

fn flag(map: &serde_json::Map<String, Value>, key: &str) -> bool {
    match map.get(key) {
        Some(Value::Bool(b)) => *b,
        Some(Value::Number(n)) => n.as_f64().is_some_and(|x| x != 0.0),
        _ => false,
    }
}

/// Parses a ParaView colour-map preset (see the module documentation).
pub fn parse_paraview_preset(text: &str) -> std::result::Result<ParaViewPreset, ParseError> {
    let value: Value = serde_json::from_str(text).map_err(|e| ParseError(format!("not valid JSON: {e}")))?;
    paraview_preset(&value).map_err(ParseError)
}

fn paraview_preset(value: &Value) -> std::result::Result<ParaViewPreset, String> {
    let map = match value {
        Value::Array(list) => match list.as_slice() {
            [] => return Err("an empty list of presets".into()),
            [one] => one.as_object().ok_or_else(|| format!("the preset is {}, not an object", kind(one)))?,
            many => {
                let names: Vec<String> = many
                    .iter()
                    .enumerate()
                    .map(|(i, p)| match p.get("Name").and_then(Value::as_str) {
                        Some(n) => format!("`{n}`"),
                        None => format!("#{i} (no name)"),
                    })
                    .collect();
                return Err(format!(
                    "the file holds {} ParaView presets ({}); keep the one to use in a file of its own",
                    many.len(),
                    names.join(", ")
                ));
            }
        },
        Value::Object(map) => map,
        other => return Err(format!("expected a ParaView preset object, not {}", kind(other))),
    };
    let name = map.get("Name").and_then(Value::as_str).map(str::to_string);
    if !map.contains_key("RGBPoints") {
        return Err(if map.contains_key("IndexedColors") {
            "a categorical ParaView preset (`IndexedColors`, no `RGBPoints`) is not a transfer function".into()
        } else {
            "the ParaView preset has no `RGBPoints`".into()
        });
    }
    match map.get("ColorSpace") {
        None => {}
        Some(Value::String(s)) if s.eq_ignore_ascii_case("RGB") => {}
        Some(Value::String(s)) => {
            return Err(format!(
                "ColorSpace `{s}` is not supported: vkdvr interpolates colours linearly in RGB, and only \
                 \"ColorSpace\": \"RGB\" gives the colours between the points that ParaView shows (set it to \
                 RGB to accept linear RGB between the same points)"
            ))
        }
        Some(other) => return Err(format!("`ColorSpace` must be a string, not {}", kind(other))),
    }
    for key in ["UseLogScale", "UseAboveRangeColor", "UseBelowRangeColor"] {
        if flag(map, key) {
            return Err(format!(
                "`{key}` is on: not supported (the colour function is linear in the value and clamped)"
            ));
        }
    }
    let color = quads(map, "RGBPoints")?.into_iter().map(|[x, r, g, b]| (x, [r, g, b])).collect();
    let opacity = if map.contains_key("Points") {
        let points = quads(map, "Points")?;
        for (i, &[x, _, midpoint, sharpness]) in points.iter().enumerate() {
            if midpoint != 0.5 || sharpness != 0.0 {
                return Err(format!(
                    "Points point {i} (value {x}): midpoint {midpoint} and sharpness {sharpness} are not supported; \
                     only midpoint 0.5 and sharpness 0, which make the opacity linear between points"
                ));
            }
        }
        Some(points.into_iter().map(|[x, y, _, _]| (x, y)).collect())
    } else {
        None
    };
    Ok(ParaViewPreset { name, color, opacity })
}

/// Parses the text of a transfer-function file: one of vkdvr's forms, or a ParaView preset.
pub fn parse_transfer_function_file(text: &str) -> std::result::Result<TransferFunctionFile, ParseError> {
    let value: Value = serde_json::from_str(text).map_err(|e| ParseError(format!("not valid JSON: {e}")))?;
    if is_paraview(&value) {
        return paraview_preset(&value).map(TransferFunctionFile::ParaView).map_err(ParseError);
    }
    points_form(&value).map(TransferFunctionFile::Points)
}

/// Parses the text of a transfer-function file (any of the three forms above, or a ParaView
/// preset with its own opacity `Points`, per 1 world unit).
pub fn parse_transfer_function(text: &str) -> std::result::Result<TransferFunction, ParseError> {
    match parse_transfer_function_file(text)? {
        TransferFunctionFile::Points(tf) => Ok(tf),
        TransferFunctionFile::ParaView(preset) => preset.transfer_function(None, 1.0),
    }
}

fn points_form(value: &Value) -> std::result::Result<TransferFunction, ParseError> {
    match value {
        Value::Array(_) => {
            let points = rows(value, "points", false)?;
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
    match read_transfer_function_file(path)? {
        TransferFunctionFile::Points(tf) => Ok(tf),
        TransferFunctionFile::ParaView(preset) => preset.transfer_function(None, 1.0).map_err(|e| err(e.0)),
    }
}

/// Reads a transfer-function file without completing it: a ParaView preset may need an
/// opacity from elsewhere (the scene file).
pub fn read_transfer_function_file(path: impl AsRef<Path>) -> Result<TransferFunctionFile> {
    let path = path.as_ref();
    let err = |problem: String| Error::TransferFunctionFile { path: path.to_path_buf(), problem };
    let text = super::common::read_text(path, MAX_FILE_BYTES).map_err(err)?;
    parse_transfer_function_file(&text).map_err(|e| err(e.0))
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

    #[test]
    fn paraview_presets() {
        let text = r#"[{"Name": "ct", "ColorSpace": "RGB", "NanColor": [1, 0, 0], "Creator": "x",
            "RGBPoints": [-1000, 0, 0, 0,  0, 1, 0.5, 0,  1000, 1, 1, 1],
            "Points": [-1000, 0, 0.5, 0,  200, 0.5, 0.5, 0,  1000, 1, 0.5, 0]}]"#;
        let tf = parse_transfer_function(text).unwrap();
        assert_eq!(tf.knots().collect::<Vec<_>>(), [-1000.0, 0.0, 200.0, 1000.0]);
        assert_eq!(tf.color_at(-500.0), [0.5, 0.25, 0.0]);
        assert!((tf.extinction_at(200.0) - std::f64::consts::LN_2).abs() < 1e-15);
        assert_eq!(tf.extinction_at(1000.0), f64::INFINITY);
        let preset = match parse_transfer_function_file(text).unwrap() {
            TransferFunctionFile::ParaView(p) => p,
            other => panic!("{other:?}"),
        };
        assert_eq!(preset.name.as_deref(), Some("ct"));
        // Colours only: the opacity comes from elsewhere, per its unit distance.
        let colours = r#"{"RGBPoints": [0, 0, 0, 1, 1, 1, 0, 0]}"#;
        let preset = parse_paraview_preset(colours).unwrap();
        assert_eq!(preset.opacity, None);
        let tf = preset.transfer_function(Some(&[(0.5, 0.5)]), 2.0).unwrap();
        assert!((tf.extinction_at(0.0) - std::f64::consts::LN_2 / 2.0).abs() < 1e-15);
        assert_eq!(tf.color_at(0.5), [0.5, 0.0, 0.5]);
    }

    #[test]
    fn paraview_refusals_say_why() {
        let cases = [
            (
                r#"{"ColorSpace": "Diverging", "RGBPoints": [0,0,0,1, 1,1,0,0], "Points": [0,0,0.5,0]}"#,
                "ColorSpace `Diverging` is not supported",
            ),
            (r#"{"ColorSpace": "Lab", "RGBPoints": [0,0,0,1, 1,1,0,0]}"#, "ColorSpace `Lab`"),
            (
                r#"{"RGBPoints": [0,0,0,1, 1,1,0], "Points": [0,0,0.5,0]}"#,
                "`RGBPoints` has 7 numbers, not a multiple of 4",
            ),
            (
                r#"{"RGBPoints": [0,0,0,1, 1,1,0,0], "Points": [0,0,0.5,0, 1,1,0.3,0]}"#,
                "Points point 1 (value 1): midpoint 0.3",
            ),
            (r#"{"RGBPoints": [0,0,0,1, 1,1,0,0], "Points": [0,0,0.5,0, 1,1,0.5,1]}"#, "sharpness 1 are not supported"),
            (
                r#"{"RGBPoints": [0,0,0,1, 1,1,0,0], "Points": [0.9,0,0.5,0, 0.7,1,0.5,0]}"#,
                "Points point 1: value 0.7 is below the previous 0.9",
            ),
            (
                r#"{"RGBPoints": [1,0,0,1, 0,1,0,0], "Points": [0,0,0.5,0]}"#,
                "RGBPoints point 1: value 0 is below the previous 1",
            ),
            (r#"{"RGBPoints": [0,0,0,1, 1,1,0,0], "Points": [0,1.5,0.5,0]}"#, "Points point 0: opacity 1.5"),
            (r#"{"RGBPoints": [0,0,0,1], "Points": [0,"a",0.5,0]}"#, "Points point 0: entry 1 is a string"),
            (r#"{"RGBPoints": [0,0,0,1, 1,1,0,0]}"#, "no opacity `Points`"),
            (r#"{"RGBPoints": [0,0,0,1], "Points": [0,0,0.5,0], "UseLogScale": true}"#, "`UseLogScale` is on"),
            (r#"{"IndexedColors": [1,0,0]}"#, "categorical"),
            (
                r#"[{"Name": "a", "RGBPoints": [0,0,0,0]}, {"Name": "b", "RGBPoints": [0,0,0,0]}]"#,
                "2 ParaView presets (`a`, `b`)",
            ),
        ];
        for (text, want) in cases {
            let e = parse_transfer_function(text).unwrap_err().0;
            assert!(e.contains(want), "{text}: `{e}` does not mention `{want}`");
        }
        let both = parse_paraview_preset(r#"{"RGBPoints": [0,0,0,1], "Points": [0,0,0.5,0]}"#).unwrap();
        assert!(both.transfer_function(Some(&[(0.0, 0.0)]), 1.0).unwrap_err().0.contains("keep one of them"));
    }
}
