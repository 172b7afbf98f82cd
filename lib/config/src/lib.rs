//! Configs checked before any work. Every config type implements
//! [`Validate`], listing each of its fields with the range it allows;
//! [`load`] parses a TOML file (unknown fields refused, missing ones
//! defaulted) and then checks it, so a bad value is one error naming the
//! file, every bad field and its allowed range:
//!
//! ```text
//! config assets/configs/recon.toml: 2 bad fields:
//!   gcn.layers = 0: must be at least 1
//!   eval_points = 0: must be at least 1
//! ```
//!
//! Nothing is silently changed: a value outside its range is refused, never
//! clamped.

pub mod limits;
pub mod protocol;
pub mod reference;

use std::fmt::Display;
use std::path::{Path, PathBuf};

/// A config that can check its own fields.
pub trait Validate {
    /// Reports every field outside its allowed range to `checks`.
    fn validate(&self, checks: &mut Checks);
}

/// A config that cannot be used: the file (or where the values came from)
/// and every bad field.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {error}")]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("config {path} is not valid: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config {path}: {} bad field{}:\n  {}", problems.len(), if problems.len() == 1 { "" } else { "s" }, problems.join("\n  "))]
    Fields {
        path: PathBuf,
        problems: Vec<String>,
    },
}

/// The problems found in one config, each `field = value: allowed range`.
#[derive(Debug, Default)]
pub struct Checks {
    prefix: String,
    problems: Vec<String>,
    /// Set by [`Checks::describing`]: every rule a check applies, passed or
    /// not, as `(field, allowed)`.
    rules: Option<Vec<(String, String)>>,
}

impl Checks {
    pub fn new() -> Self {
        Self::default()
    }

    /// Checks that also record every rule they apply, passed or not (the
    /// configs' reference lists them: [`reference`]).
    pub fn describing() -> Self {
        Checks {
            rules: Some(Vec::new()),
            ..Self::default()
        }
    }

    /// The rules recorded by a [`describing`](Self::describing) run, as
    /// `(field, allowed)` with `allowed` phrased "must …".
    pub fn rules(&self) -> &[(String, String)] {
        self.rules.as_deref().unwrap_or(&[])
    }

    /// Declares the rule `field` must follow (phrased "must …"), for the
    /// reference; a check written by hand (a rule across fields, then
    /// [`fail`](Self::fail)) calls it so that its rule is documented too.
    pub fn rule(&mut self, field: &str, allowed: &str) {
        let name = self.name(field);
        if let Some(rules) = &mut self.rules {
            rules.push((name, allowed.to_string()));
        }
    }

    /// [`rule`](Self::rule), then a failure unless `ok`.
    fn require(&mut self, field: &str, value: impl Display, ok: bool, allowed: &str) {
        self.rule(field, allowed);
        if !ok {
            self.fail(field, value, allowed);
        }
    }

    /// The problems found so far.
    pub fn problems(&self) -> &[String] {
        &self.problems
    }

    fn name(&self, field: &str) -> String {
        format!("{}{field}", self.prefix)
    }

    /// Records a problem with `field` (its value shown as given).
    pub fn fail(&mut self, field: &str, value: impl Display, allowed: &str) {
        let name = self.name(field);
        self.problems.push(format!("{name} = {value}: {allowed}"));
    }

    /// `value ≥ min` (counts, sizes, epochs).
    pub fn at_least<T: PartialOrd + Display + Copy>(&mut self, field: &str, value: T, min: T) {
        self.require(
            field,
            value,
            value >= min,
            &format!("must be at least {min}"),
        );
    }

    /// `min ≤ value ≤ max`.
    pub fn between<T: PartialOrd + Display + Copy>(
        &mut self,
        field: &str,
        value: T,
        min: T,
        max: T,
    ) {
        let ok = value >= min && value <= max;
        self.require(field, value, ok, &format!("must be within {min} ..= {max}"));
    }

    /// A finite number above zero (learning rates, lengths, masses).
    pub fn positive<T: Into<f64> + Display + Copy>(&mut self, field: &str, value: T) {
        let v: f64 = value.into();
        let ok = v.is_finite() && v > 0.0;
        self.require(field, value, ok, "must be a finite number above 0");
    }

    /// A finite number at or above zero.
    pub fn non_negative<T: Into<f64> + Display + Copy>(&mut self, field: &str, value: T) {
        let v: f64 = value.into();
        let ok = v.is_finite() && v >= 0.0;
        self.require(field, value, ok, "must be a finite number at or above 0");
    }

    /// A finite number within `min ..= max`.
    pub fn within<T: Into<f64> + Display + Copy>(
        &mut self,
        field: &str,
        value: T,
        min: f64,
        max: f64,
    ) {
        let v: f64 = value.into();
        let ok = v.is_finite() && v >= min && v <= max;
        self.require(field, value, ok, &format!("must be within {min} ..= {max}"));
    }

    /// A fraction within `0 < value ≤ 1` (a share, a decay factor).
    pub fn positive_fraction<T: Into<f64> + Display + Copy>(&mut self, field: &str, value: T) {
        let v: f64 = value.into();
        let ok = v.is_finite() && v > 0.0 && v <= 1.0;
        self.require(field, value, ok, "must be within 0 < x ≤ 1");
    }

    /// One of `allowed`.
    pub fn one_of(&mut self, field: &str, value: &str, allowed: &[&str]) {
        let ok = allowed.contains(&value);
        let rule = format!("must be one of {}", allowed.join(", "));
        self.require(field, format!("{value:?}"), ok, &rule);
    }

    /// A config's estimated memory, `bytes` (what it is made of in
    /// `what`), against the memory this process may use
    /// ([`limits::memory_limit`]: the machine's, or less under `ulimit -v`
    /// or a cgroup limit): refused, with both figures, when it does not
    /// fit. Only checked when every field so far is valid (an estimate
    /// from refused values says nothing more).
    pub fn fits_in_memory(&mut self, what: &str, bytes: f64) {
        if !self.problems.is_empty() {
            return;
        }
        let Some((limit, by)) = limits::memory_limit() else {
            return;
        };
        if bytes.is_nan() || bytes > limit as f64 {
            self.problems.push(format!(
                "{}memory: {what} needs at least {}, more than the {} of {by}: lower those sizes",
                self.prefix,
                limits::gib(bytes),
                limits::gib(limit as f64)
            ));
        }
    }

    /// A path that names something (not `""`).
    pub fn path(&mut self, field: &str, path: &Path) {
        let ok = !path.as_os_str().is_empty();
        self.require(field, "\"\"", ok, "must name a folder");
    }

    /// A list that is not empty.
    pub fn non_empty<T>(&mut self, field: &str, list: &[T]) {
        self.require(
            field,
            "[]",
            !list.is_empty(),
            "must list at least one value",
        );
    }

    /// A non-empty list whose every item passes `check` (named
    /// `field[i]`).
    pub fn each<T>(
        &mut self,
        field: &str,
        list: &[T],
        mut check: impl FnMut(&mut Checks, &str, &T),
    ) {
        self.non_empty(field, list);
        for (i, item) in list.iter().enumerate() {
            check(self, &format!("{field}[{i}]"), item);
        }
    }

    /// A non-empty list whose every item is within `min ..= max`
    /// ([`between`](Self::between)).
    pub fn each_between<T: PartialOrd + Display + Copy>(
        &mut self,
        field: &str,
        list: &[T],
        min: T,
        max: T,
    ) {
        self.each(field, list, |c, f, &v| c.between(f, v, min, max));
    }

    /// A non-empty list of finite numbers within `min ..= max`
    /// ([`within`](Self::within)).
    pub fn each_within<T: Into<f64> + Display + Copy>(
        &mut self,
        field: &str,
        list: &[T],
        min: f64,
        max: f64,
    ) {
        self.each(field, list, |c, f, &v| c.within(f, v, min, max));
    }

    /// A non-empty list of fractions within `0 < x ≤ 1`
    /// ([`positive_fraction`](Self::positive_fraction)).
    pub fn each_positive_fraction<T: Into<f64> + Display + Copy>(
        &mut self,
        field: &str,
        list: &[T],
    ) {
        self.each(field, list, |c, f, &v| c.positive_fraction(f, v));
    }

    /// Checks a nested table, its fields named `table.field`.
    pub fn table(&mut self, table: &str, value: &impl Validate) {
        let nested = format!("{}{table}.", self.prefix);
        let saved = std::mem::replace(&mut self.prefix, nested);
        value.validate(self);
        self.prefix = saved;
    }

    /// The error for `path`, if any field failed.
    pub fn into_result(self, path: &Path) -> Result<(), ConfigError> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Fields {
                path: path.to_path_buf(),
                problems: self.problems,
            })
        }
    }
}

/// Checks `config`; `source` names where it came from in the error (its
/// file, or e.g. "the built-in defaults").
pub fn check<T: Validate>(config: &T, source: &Path) -> Result<(), ConfigError> {
    let mut checks = Checks::new();
    config.validate(&mut checks);
    checks.into_result(source)
}

/// Parses `text` as a config over `T`'s defaults (`path` only names it in
/// errors) and checks it. A field the file leaves out takes its default,
/// in a table the file gives in part too: `[fit]` with only `epochs` keeps
/// the trainer's learning rate, not a table type's own default.
pub fn parse<T>(text: &str, path: &Path) -> Result<T, ConfigError>
where
    T: serde::de::DeserializeOwned + serde::Serialize + Default + Validate,
{
    parse_migrated(text, path, |_| Ok(false))
}

/// [`parse`], with `migrate` first rewriting the file's top-level table
/// from an older layout of the same config: it says whether it changed
/// anything, and may refuse the file with a message.
pub fn parse_migrated<T>(
    text: &str,
    path: &Path,
    migrate: impl FnOnce(&mut toml::Table) -> Result<bool, String>,
) -> Result<T, ConfigError>
where
    T: serde::de::DeserializeOwned + serde::Serialize + Default + Validate,
{
    let parse_error = |message: String| ConfigError::Parse {
        path: path.to_path_buf(),
        message,
    };
    let mut given: toml::Table = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
    let migrated = migrate(&mut given).map_err(parse_error)?;
    let mut merged = toml::Table::try_from(T::default()).expect("a config's defaults serialise");
    merge_tables(&mut merged, given);
    let config: T = toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| {
            // The merged table has no positions: the file's own error (the same
            // unknown field or wrong type, with its line) where it has one.
            let own = (!migrated)
                .then(|| toml::from_str::<T>(text).err())
                .flatten()
                .map(|e| e.to_string())
                .filter(|m| !m.contains("missing field"));
            parse_error(own.unwrap_or_else(|| e.to_string()))
        })?;
    check(&config, path)?;
    Ok(config)
}

/// `given` laid over `base`: a table in both is merged key by key, any
/// other value of `given` replaces `base`'s.
fn merge_tables(base: &mut toml::Table, given: toml::Table) {
    for (key, value) in given {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(g)) => merge_tables(b, g),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// Reads a TOML config file and checks every field ([`parse`]).
pub fn load<T>(path: &Path) -> Result<T, ConfigError>
where
    T: serde::de::DeserializeOwned + serde::Serialize + Default + Validate,
{
    parse(&read(path)?, path)
}

/// A config file's text.
pub fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
        path: path.to_path_buf(),
        error,
    })
}

/// For tests of a config type: parses `text` (a snippet of TOML) and
/// returns the error's text, or panics when the config is accepted.
pub fn refusal<T>(text: &str) -> String
where
    T: serde::de::DeserializeOwned + serde::Serialize + Default + Validate,
{
    match parse::<T>(text, Path::new("case.toml")) {
        Ok(_) => panic!("accepted: {text}"),
        Err(e) => e.to_string(),
    }
}

/// For tests of a config type: `T`'s defaults with the dotted `field` set
/// to `value`, as a config file would give it, parsed and checked; the
/// error's text, or a panic when the config is accepted.
pub fn refusal_of_field<T>(field: &str, value: toml::Value) -> String
where
    T: serde::de::DeserializeOwned + serde::Serialize + Default + Validate,
{
    let mut root = toml::Value::try_from(T::default()).expect("a config serialises");
    let mut at = &mut root;
    let parts: Vec<&str> = field.split('.').collect();
    for part in &parts[..parts.len() - 1] {
        at = at
            .get_mut(*part)
            .unwrap_or_else(|| panic!("no table {part} in {field}"));
    }
    let table = at.as_table_mut().expect("a table");
    let last = parts[parts.len() - 1];
    assert!(table.contains_key(last), "no field {field} in the defaults");
    table.insert(last.to_string(), value);
    refusal::<T>(&toml::to_string(&root).expect("TOML"))
}

/// Every leaf of `value` (a value that is not a table), with its dotted
/// path (`table.field` for nested tables).
pub fn leaves(value: &toml::Value) -> Vec<(String, toml::Value)> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<(String, toml::Value)>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let name = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&name, v, out);
                }
            }
            other => out.push((prefix.to_string(), other.clone())),
        }
    }
    let mut out = Vec::new();
    walk("", value, &mut out);
    out
}

/// For tests of a config type: every field (`table.field` for nested
/// tables, dotted) that holds a number or a list of numbers in `T`'s
/// defaults, so a test can check that each of them has a refusal case.
pub fn numeric_fields<T: serde::Serialize + Default>() -> Vec<String> {
    let value = toml::Value::try_from(T::default()).expect("a config serialises");
    let number = |v: &toml::Value| matches!(v, toml::Value::Integer(_) | toml::Value::Float(_));
    let mut out: Vec<String> = leaves(&value)
        .into_iter()
        .filter(|(_, v)| number(v) || v.as_array().is_some_and(|a| a.iter().any(number)))
        .map(|(name, _)| name)
        .collect();
    out.sort();
    out
}

/// For the config tests of other crates: refusal cases and the check that
/// every numeric field of a config type has one.
pub mod testing {
    use super::{Validate, numeric_fields, refusal_of_field};
    pub use toml::Value;

    /// A refusal case as one line, `field = value → what the error must
    /// say`: the dotted field, the bad value in TOML, and a part of the
    /// expected message.
    pub type Case = &'static str;

    /// The cases of a case file (one [`Case`] a line; blank lines and lines
    /// starting with `#` are skipped), as `include_str!` gives it.
    pub fn cases(text: &'static str) -> Vec<Case> {
        text.lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .collect()
    }

    /// The (field, value, expected text) of a [`Case`].
    fn parse_case(case: &str) -> (&str, Value, &str) {
        let (assignment, expected) = case
            .split_once(" → ")
            .unwrap_or_else(|| panic!("{case:?}: a case is `field = value → expected`"));
        let (field, value) = assignment
            .split_once(" = ")
            .unwrap_or_else(|| panic!("{case:?}: a case is `field = value → expected`"));
        let table: toml::Table = toml::from_str(&format!("v = {value}"))
            .unwrap_or_else(|e| panic!("{case:?}: the value is not TOML: {e}"));
        (field, table["v"].clone(), expected)
    }

    /// Every case is refused with its text and the file named, and every
    /// numeric field of `T`'s defaults has a case or is in `any` (fields
    /// that take any value, such as seeds).
    pub fn check_cases<T>(cases: &[Case], any: &[&str])
    where
        T: serde::de::DeserializeOwned + serde::Serialize + Default + Validate,
    {
        let cases: Vec<_> = cases.iter().map(|c| parse_case(c)).collect();
        for (field, value, expected) in &cases {
            let e = refusal_of_field::<T>(field, value.clone());
            assert!(
                e.contains("config case.toml") && e.contains(expected),
                "{field} = {value}: expected {expected:?} in {e}"
            );
        }
        for field in numeric_fields::<T>() {
            assert!(
                any.contains(&field.as_str()) || cases.iter().any(|c| c.0 == field),
                "{} has no refusal case for {field}",
                std::any::type_name::<T>()
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize, serde::Serialize, Default)]
    #[serde(deny_unknown_fields, default)]
    struct Inner {
        layers: usize,
        width: usize,
    }
    impl Validate for Inner {
        fn validate(&self, c: &mut Checks) {
            c.at_least("layers", self.layers, 1);
        }
    }

    #[derive(serde::Deserialize, serde::Serialize)]
    #[serde(deny_unknown_fields, default)]
    struct Example {
        rate: f64,
        epochs: u64,
        device: String,
        grid: Vec<f64>,
        inner: Inner,
    }
    impl Default for Example {
        fn default() -> Self {
            Example {
                rate: 0.1,
                epochs: 3,
                device: "cpu".into(),
                grid: vec![0.5],
                inner: Inner {
                    layers: 2,
                    width: 5,
                },
            }
        }
    }
    impl Validate for Example {
        fn validate(&self, c: &mut Checks) {
            c.positive("rate", self.rate);
            c.at_least("epochs", self.epochs, 1);
            c.one_of("device", &self.device, &["cpu", "wgpu"]);
            c.each_within("grid", &self.grid, 0.0, 1.0);
            c.table("inner", &self.inner);
        }
    }

    #[test]
    fn every_bad_field_is_named_with_its_range_in_one_error() {
        let e = refusal::<Example>(
            "rate = -1.0\nepochs = 0\ndevice = \"gpu\"\ngrid = [2.0]\n[inner]\nlayers = 0\n",
        );
        assert!(e.starts_with("config case.toml: 5 bad fields"), "{e}");
        for part in [
            "rate = -1: must be a finite number above 0",
            "epochs = 0: must be at least 1",
            "device = \"gpu\": must be one of cpu, wgpu",
            "grid[0] = 2: must be within 0 ..= 1",
            "inner.layers = 0: must be at least 1",
        ] {
            assert!(e.contains(part), "{part} in {e}");
        }
        assert!(
            refusal::<Example>("grid = []").contains("grid = []: must list at least one value")
        );
        assert!(refusal::<Example>("rate = nan").contains("rate = NaN"));
        assert!(refusal::<Example>("rats = 1").contains("unknown field"));
        assert!(parse::<Example>("", Path::new("x")).is_ok());
    }

    #[test]
    fn numeric_fields_lists_nested_and_list_fields() {
        assert_eq!(
            numeric_fields::<Example>(),
            ["epochs", "grid", "inner.layers", "inner.width", "rate"]
        );
    }

    #[test]
    fn a_table_given_in_part_keeps_the_configs_defaults_for_the_rest() {
        // Inner's own default width is 0; the config's is 5.
        let e: Example = parse("[inner]\nlayers = 3\n", Path::new("x")).unwrap();
        assert_eq!((e.inner.layers, e.inner.width, e.epochs), (3, 5, 3));
        // A wrong type or an unknown field still names its line.
        for text in ["epochs = \"x\"\n", "[inner]\nlayers = 3\nwidht = 1\n"] {
            let e = refusal::<Example>(text);
            assert!(e.contains("line"), "{e}");
        }
        // An older layout moved into place before the defaults are laid under it.
        let e: Example = parse_migrated("layers = 4\n", Path::new("x"), |t| {
            let v = t.remove("layers").unwrap();
            t.insert(
                "inner".into(),
                toml::Value::Table([("layers".into(), v)].into_iter().collect()),
            );
            Ok(true)
        })
        .unwrap();
        assert_eq!((e.inner.layers, e.inner.width), (4, 5));
    }

    #[test]
    fn a_missing_file_is_named() {
        let e = load::<Example>(Path::new("no/such.toml"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("no/such.toml"), "{e}");
    }
}
