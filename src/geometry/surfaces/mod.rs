//! The closed-form families (one per file) and the closed-form **model file** that names one.
//!
//! A model file is TOML; its stem is the model's name:
//! ```toml
//! family = "ellipsoid"        # one of FAMILIES
//! a = 3.0                     # the family's parameters, all required
//! b = 2.0
//! c = 1.5
//! [domain]                    # optional: the (u, v) rectangle of the lookup table
//! u = [0.0, 6.283185307179586]
//! v = [-1.4, 1.4]
//! [table]                     # optional: lookup-table grid, default 100 × 100
//! nu = 100
//! nv = 100
//! ```

pub mod crossed_trough;
pub mod ellipsoid;
pub mod elliptic_cylinder;
pub mod elliptic_paraboloid;
pub mod monkey_saddle;
pub mod sphere;
pub mod torus;

use std::path::{Path, PathBuf};

use super::surface::{Domain, Surface};

/// Every family a model file may name, with its required parameters.
pub const FAMILIES: &[(&str, &[&str])] = &[
    ("ellipsoid", &["a", "b", "c"]),
    ("elliptic_paraboloid", &["a", "b"]),
    ("monkey_saddle", &[]),
    ("crossed_trough", &[]),
    ("sphere", &["radius"]),
    ("cylinder", &["radius", "height"]),
    ("elliptic_cylinder", &["a", "b", "height"]),
    ("torus", &["major", "minor"]),
];

/// What can be wrong with a closed-form model file.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// The file could not be read.
    #[error("{path}: cannot read the model file: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// The TOML does not parse.
    #[error("{path}: not valid TOML: {message}")]
    Syntax { path: PathBuf, message: String },
    /// A required key is absent.
    #[error("{path}: missing key `{key}`")]
    MissingKey { path: PathBuf, key: String },
    /// The family is not one we know.
    #[error("{path}: unknown family `{family}` (known: {known})")]
    UnknownFamily { path: PathBuf, family: String, known: String },
    /// A family's parameter is absent.
    #[error("{path}: family `{family}` needs parameter `{param}`, which is missing")]
    MissingParameter { path: PathBuf, family: String, param: String },
    /// A key that nothing reads (most often a typo).
    #[error("{path}: unknown key `{key}` for family `{family}` (expected: {expected})")]
    UnknownKey { path: PathBuf, key: String, family: String, expected: String },
    /// A value of the wrong type or range.
    #[error("{path}: `{key}` {reason}")]
    BadValue { path: PathBuf, key: String, reason: String },
}

/// A parsed closed-form model file: the surface, its table domain and grid.
#[derive(Debug)]
pub struct ClosedFormSpec {
    /// The surface itself.
    pub surface: Box<dyn Surface>,
    /// The `(u, v)` rectangle sampled by the lookup table and searched.
    pub domain: Domain,
    /// Table grid size along `u` and `v`.
    pub grid: (usize, usize),
    /// The parameters as read, for display and hashing.
    pub params: Vec<(String, f64)>,
}

/// Builds a surface from a family name and its parameters (in any order).
pub fn build_surface(family: &str, params: &[(String, f64)]) -> Result<Box<dyn Surface>, String> {
    let get = |name: &str| -> Result<f64, String> {
        params.iter().find(|(k, _)| k == name).map(|(_, v)| *v).ok_or_else(|| format!("missing parameter `{name}`"))
    };
    let surface: Box<dyn Surface> = match family {
        "ellipsoid" => Box::new(ellipsoid::Ellipsoid { a: get("a")?, b: get("b")?, c: get("c")? }),
        "elliptic_paraboloid" => Box::new(elliptic_paraboloid::EllipticParaboloid { a: get("a")?, b: get("b")? }),
        "monkey_saddle" => Box::new(monkey_saddle::MonkeySaddle),
        "crossed_trough" => Box::new(crossed_trough::CrossedTrough),
        "sphere" => Box::new(sphere::Sphere { radius: get("radius")? }),
        "cylinder" => {
            let r = get("radius")?;
            Box::new(elliptic_cylinder::EllipticCylinder { a: r, b: r, half_height: 0.5 * get("height")?, family_name: "cylinder" })
        }
        "elliptic_cylinder" => Box::new(elliptic_cylinder::EllipticCylinder {
            a: get("a")?,
            b: get("b")?,
            half_height: 0.5 * get("height")?,
            family_name: "elliptic_cylinder",
        }),
        "torus" => {
            let (major, minor) = (get("major")?, get("minor")?);
            if minor >= major {
                return Err(format!("torus needs minor < major, got minor {minor} and major {major}"));
            }
            Box::new(torus::Torus { major, minor })
        }
        other => return Err(format!("unknown family `{other}`")),
    };
    Ok(surface)
}

/// Reads and validates a closed-form model file.
pub fn read_model_file(path: &Path) -> Result<ClosedFormSpec, ModelFileError> {
    let text = crate::io::read_text_capped(path, crate::io::MAX_MODEL_FILE_BYTES, "closed-form model file")
        .map_err(|source| ModelFileError::Io { path: path.to_owned(), source })?;
    parse_model_text(path, &text)
}

/// Parses the text of a closed-form model file; `path` names it in errors.
pub fn parse_model_text(path: &Path, text: &str) -> Result<ClosedFormSpec, ModelFileError> {
    let p = || path.to_owned();
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| ModelFileError::Syntax {
        path: p(),
        // The problem itself (the error's display starts with only its place, then a snippet).
        message: e.message().trim().to_string() + &location_suffix(text, e.span()),
    })?;
    let family = match table.get("family") {
        Some(toml::Value::String(s)) => s.clone(),
        Some(_) => return Err(ModelFileError::BadValue { path: p(), key: "family".into(), reason: "must be a string".into() }),
        None => return Err(ModelFileError::MissingKey { path: p(), key: "family".into() }),
    };
    let Some((_, required)) = FAMILIES.iter().find(|(f, _)| *f == family) else {
        let known = FAMILIES.iter().map(|(f, _)| *f).collect::<Vec<_>>().join(", ");
        return Err(ModelFileError::UnknownFamily { path: p(), family, known });
    };
    let number = |key: &str, v: &toml::Value| -> Result<f64, ModelFileError> {
        let x = match v {
            toml::Value::Float(x) => *x,
            toml::Value::Integer(i) => *i as f64,
            _ => return Err(ModelFileError::BadValue { path: p(), key: key.into(), reason: "must be a number".into() }),
        };
        if !x.is_finite() {
            return Err(ModelFileError::BadValue { path: p(), key: key.into(), reason: format!("must be finite, got {x}") });
        }
        Ok(x)
    };
    let mut params = Vec::new();
    for name in required.iter() {
        let Some(v) = table.get(*name) else {
            return Err(ModelFileError::MissingParameter { path: p(), family: family.clone(), param: (*name).into() });
        };
        let x = number(name, v)?;
        if x <= 0.0 {
            return Err(ModelFileError::BadValue { path: p(), key: (*name).into(), reason: format!("must be positive, got {x}") });
        }
        params.push(((*name).to_string(), x));
    }
    for key in table.keys() {
        if key != "family" && key != "domain" && key != "table" && !required.contains(&key.as_str()) {
            let mut expected: Vec<&str> = vec!["family"];
            expected.extend(required.iter());
            expected.extend(["domain", "table"]);
            return Err(ModelFileError::UnknownKey { path: p(), key: key.clone(), family, expected: expected.join(", ") });
        }
    }
    let surface = build_surface(&family, &params).map_err(|reason| ModelFileError::BadValue { path: p(), key: family.clone(), reason })?;
    // A typo inside a section is refused as one at the top level is.
    let only_keys = |section: &toml::Table, name: &str, allowed: &[&str]| match section.keys().find(|k| !allowed.contains(&k.as_str())) {
        Some(key) => Err(ModelFileError::UnknownKey {
            path: p(),
            key: format!("{name}.{key}"),
            family: family.clone(),
            expected: allowed.iter().map(|a| format!("{name}.{a}")).collect::<Vec<_>>().join(", "),
        }),
        None => Ok(()),
    };
    let mut domain = surface.default_domain();
    if let Some(d) = table.get("domain") {
        let toml::Value::Table(d) = d else {
            return Err(ModelFileError::BadValue { path: p(), key: "domain".into(), reason: "must be a table with `u` and `v`".into() });
        };
        only_keys(d, "domain", &["u", "v"])?;
        for (key, slot) in [("u", &mut domain.u), ("v", &mut domain.v)] {
            if let Some(v) = d.get(key) {
                let full = format!("domain.{key}");
                let toml::Value::Array(a) = v else {
                    return Err(ModelFileError::BadValue { path: p(), key: full, reason: "must be [low, high]".into() });
                };
                if a.len() != 2 {
                    return Err(ModelFileError::BadValue { path: p(), key: full, reason: format!("must have 2 numbers, has {}", a.len()) });
                }
                let (lo, hi) = (number(&full, &a[0])?, number(&full, &a[1])?);
                if lo >= hi {
                    return Err(ModelFileError::BadValue { path: p(), key: full, reason: format!("low {lo} must be below high {hi}") });
                }
                *slot = (lo, hi);
            }
        }
        // A user-given range that is not a full period is not periodic any more.
        domain.u_periodic &= (domain.u.1 - domain.u.0 - std::f64::consts::TAU).abs() < 1e-9;
        domain.v_periodic &= (domain.v.1 - domain.v.0 - std::f64::consts::TAU).abs() < 1e-9;
    }
    let mut grid = (100, 100);
    if let Some(t) = table.get("table") {
        let toml::Value::Table(t) = t else {
            return Err(ModelFileError::BadValue { path: p(), key: "table".into(), reason: "must be a table with `nu` and `nv`".into() });
        };
        only_keys(t, "table", &["nu", "nv"])?;
        for (key, slot) in [("nu", &mut grid.0), ("nv", &mut grid.1)] {
            if let Some(v) = t.get(key) {
                match v {
                    toml::Value::Integer(i) if (2..=2000).contains(i) => *slot = *i as usize,
                    _ => {
                        return Err(ModelFileError::BadValue {
                            path: p(),
                            key: format!("table.{key}"),
                            reason: "must be an integer from 2 to 2000".into(),
                        });
                    }
                }
            }
        }
    }
    Ok(ClosedFormSpec { surface, domain, grid, params })
}

fn location_suffix(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    let Some(span) = span else { return String::new() };
    let before = &text[..span.start.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!(" (line {line}, column {col})")
}
