//! The reference of a config or a JSON file a run writes, generated from
//! its type: every field (dotted, as a TOML table or a JSON path names it),
//! its type, its doc comment and, for a config, its default and the range
//! [`Validate`] allows. The book's reference pages are made by these
//! functions, and a test compares them with the committed pages, so the
//! reference cannot drift from the code.

use crate::{Checks, Validate};
use schemars::JsonSchema;
use serde_json::{Map, Value};
use std::collections::BTreeMap;

/// One documented field.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    /// The dotted path (`fit.learning_rate`; `rows[].cd` for the items of
    /// a list of tables).
    pub path: String,
    /// The field's type in words (`integer ≥ 0`, `list of number`,
    /// `"chamfer" | "log_chamfer"`, `table`).
    pub kind: String,
    /// The doc comment, on one line.
    pub doc: String,
}

/// Every field of `T`'s schema, tables before their fields.
pub fn fields<T: JsonSchema>() -> Vec<Field> {
    let schema = schemars::schema_for!(T);
    let root = schema.as_value().clone();
    let defs = root
        .get("$defs")
        .and_then(Value::as_object)
        .cloned()
        .unwrap_or_default();
    let mut out = Vec::new();
    walk(&root, &defs, "", &mut out, 0);
    out
}

/// A config's reference table: every field, its type, default, allowed
/// range and meaning. Fields the defaults leave unset show `unset`.
pub fn config_table<T: JsonSchema + serde::Serialize + Default + Validate>() -> String {
    config_table_of(&T::default(), &[])
}

/// [`config_table`] for a config without defaults for every field: the
/// defaults shown are `example`'s, but for the fields in `required`, which
/// a file must give.
pub fn config_table_of<T: JsonSchema + serde::Serialize + Validate>(
    example: &T,
    required: &[&str],
) -> String {
    let defaults = toml::Table::try_from(example).expect("a config's defaults serialise");
    let mut checks = Checks::describing();
    example.validate(&mut checks);
    let mut rules: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (field, allowed) in checks.rules() {
        let allowed = allowed
            .strip_prefix("must be ")
            .or_else(|| allowed.strip_prefix("must "))
            .unwrap_or(allowed);
        // A rule of a list's items (`sizes[2]`) is the list's, for each item.
        let field = unindexed(field);
        let (field, allowed) = match field.strip_suffix("[]") {
            Some(list) => (list.to_string(), format!("each item {allowed}")),
            None => (field, allowed.to_string()),
        };
        let list = rules.entry(field).or_default();
        if !list.contains(&allowed) {
            list.push(allowed);
        }
    }
    let mut md =
        String::from("| Field | Type | Default | Allowed | Meaning |\n|---|---|---|---|---|\n");
    for f in fields::<T>() {
        let default = if f.kind == "table" {
            String::new()
        } else if required.contains(&f.path.as_str()) {
            "required".into()
        } else {
            match lookup(&defaults, &f.path) {
                Some(v) => format!("`{}`", inline(v)),
                None => "unset".into(),
            }
        };
        let allowed = rules.get(&f.path).map(|r| r.join("; ")).unwrap_or_default();
        md.push_str(&format!(
            "| `{}` | {} | {} | {} | {} |\n",
            f.path,
            cell(&f.kind),
            cell(&default),
            cell(&allowed),
            cell(&f.doc)
        ));
    }
    md
}

/// A JSON file's reference table: every field, its type and meaning.
pub fn json_table<T: JsonSchema>() -> String {
    let mut md = String::from("| Field | Type | Meaning |\n|---|---|---|\n");
    for f in fields::<T>() {
        md.push_str(&format!(
            "| `{}` | {} | {} |\n",
            f.path,
            cell(&f.kind),
            cell(&f.doc)
        ));
    }
    md
}

/// `list[3].x` → `list[].x`: a rule about one item is the rule of every item.
fn unindexed(field: &str) -> String {
    let mut out = String::with_capacity(field.len());
    let mut in_index = false;
    for c in field.chars() {
        match c {
            '[' => {
                in_index = true;
                out.push('[');
            }
            ']' => {
                in_index = false;
                out.push(']');
            }
            _ if in_index => {}
            _ => out.push(c),
        }
    }
    out
}

fn lookup<'a>(table: &'a toml::Table, path: &str) -> Option<&'a toml::Value> {
    let mut parts = path.split('.');
    let mut value = table.get(parts.next()?)?;
    for part in parts {
        value = value.as_table()?.get(part)?;
    }
    Some(value)
}

/// A TOML value on one line, long lists cut; an `f32` field's value as
/// the `f32` prints (`0.001`, not the `f64` widening `0.0010000000474974513`).
fn inline(value: &toml::Value) -> String {
    let text = toml_text(value);
    if text.chars().count() > 60 {
        let cut: String = text.chars().take(57).collect();
        format!("{cut}…")
    } else {
        text
    }
}

fn toml_text(value: &toml::Value) -> String {
    match value {
        toml::Value::Float(x) => {
            let narrow = *x as f32;
            if narrow as f64 == *x {
                format!("{narrow:?}")
            } else {
                format!("{x:?}")
            }
        }
        toml::Value::Array(items) => {
            let items: Vec<String> = items.iter().map(toml_text).collect();
            format!("[{}]", items.join(", "))
        }
        toml::Value::Table(t) if t.is_empty() => "{}".into(),
        toml::Value::Table(t) => {
            let items: Vec<String> = t
                .iter()
                .map(|(k, v)| format!("{k} = {}", toml_text(v)))
                .collect();
            format!("{{ {} }}", items.join(", "))
        }
        v => v.to_string().trim().to_string(),
    }
}

/// Text fit for a Markdown table cell: one line, `|` escaped, rustdoc's
/// intra-doc link brackets dropped.
fn cell(text: &str) -> String {
    let one_line = text.split_whitespace().collect::<Vec<_>>().join(" ");
    strip_doc_links(&one_line).replace('|', "\\|")
}

/// `[`x`]` → `` `x` `` and `[words](Self::x)` → `words`: rustdoc's links
/// name Rust items, which a book page cannot link to.
fn strip_doc_links(text: &str) -> String {
    let chars: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < chars.len() {
        if chars[i] == '['
            && let Some(close) = chars[i + 1..].iter().position(|&c| c == ']')
        {
            let inner: String = chars[i + 1..i + 1 + close].iter().collect();
            let after = i + 1 + close + 1;
            let is_code = inner.starts_with('`') && inner.ends_with('`') && inner.len() > 1;
            if after < chars.len() && chars[after] == '(' {
                if let Some(end) = chars[after..].iter().position(|&c| c == ')') {
                    let target: String = chars[after + 1..after + end].iter().collect();
                    if target.contains("::") || !target.contains('.') {
                        out.push_str(&inner);
                        i = after + end + 1;
                        continue;
                    }
                }
            } else if is_code {
                out.push_str(&inner);
                i = after;
                continue;
            }
        }
        out.push(chars[i]);
        i += 1;
    }
    out
}

fn resolve<'a>(schema: &'a Value, defs: &'a Map<String, Value>) -> &'a Value {
    let mut s = schema;
    for _ in 0..16 {
        match s.get("$ref").and_then(Value::as_str) {
            Some(r) => match r.rsplit('/').next().and_then(|name| defs.get(name)) {
                Some(target) => s = target,
                None => return s,
            },
            None => return s,
        }
    }
    s
}

fn description(schema: &Value) -> Option<String> {
    schema
        .get("description")
        .and_then(Value::as_str)
        .map(str::to_string)
}

/// The schema without its `null` alternative (an `Option`), and whether it
/// had one.
fn without_null(schema: &Value) -> (Value, bool) {
    if let Some(any) = schema.get("anyOf").and_then(Value::as_array) {
        let rest: Vec<&Value> = any
            .iter()
            .filter(|s| s.get("type").and_then(Value::as_str) != Some("null"))
            .collect();
        if rest.len() == 1 && rest.len() < any.len() {
            let mut s = rest[0].clone();
            if let (Some(d), Some(obj)) = (schema.get("description"), s.as_object_mut()) {
                obj.entry("description").or_insert(d.clone());
            }
            return (s, true);
        }
    }
    if let Some(types) = schema.get("type").and_then(Value::as_array) {
        let rest: Vec<&Value> = types
            .iter()
            .filter(|t| t.as_str() != Some("null"))
            .collect();
        if rest.len() == 1 && rest.len() < types.len() {
            let mut s = schema.clone();
            s["type"] = rest[0].clone();
            return (s, true);
        }
    }
    (schema.clone(), false)
}

fn is_table(schema: &Value) -> bool {
    schema.get("properties").is_some()
}

fn walk(
    schema: &Value,
    defs: &Map<String, Value>,
    prefix: &str,
    out: &mut Vec<Field>,
    depth: usize,
) {
    if depth > 12 {
        return;
    }
    let schema = resolve(schema, defs);
    let Some(props) = schema.get("properties").and_then(Value::as_object) else {
        return;
    };
    for (name, prop) in props {
        let path = format!("{prefix}{name}");
        let (inner, optional) = without_null(prop);
        let target = resolve(&inner, defs);
        let doc = description(prop)
            .or_else(|| description(&inner))
            .or_else(|| description(target))
            .unwrap_or_default();
        let optional_note = if optional { " (optional)" } else { "" };
        if is_table(target) {
            out.push(Field {
                path: path.clone(),
                kind: format!("table{optional_note}"),
                doc,
            });
            walk(target, defs, &format!("{path}."), out, depth + 1);
            continue;
        }
        // A list or map of tables: its items' fields follow.
        let items = target.get("items").map(|i| ("[]", i)).or_else(|| {
            target
                .get("additionalProperties")
                .filter(|a| a.is_object())
                .map(|a| (".<key>", a))
        });
        let variants = variant_docs(&inner, defs);
        let doc = if variants.is_empty() {
            doc
        } else {
            format!("{doc} {}", variants.join(" "))
        };
        out.push(Field {
            path: path.clone(),
            kind: format!("{}{optional_note}", kind(&inner, defs, 0)),
            doc,
        });
        if let Some((suffix, item)) = items {
            let item_target = resolve(item, defs);
            if is_table(item_target) {
                walk(
                    item_target,
                    defs,
                    &format!("{path}{suffix}."),
                    out,
                    depth + 1,
                );
            }
        }
    }
}

/// The documented variants of an enum's schema (looking through lists
/// and `Option`s), each as `` `"name"`: doc``.
fn variant_docs(schema: &Value, defs: &Map<String, Value>) -> Vec<String> {
    let (schema, _) = without_null(schema);
    let mut s = resolve(&schema, defs);
    if let Some(items) = s.get("items") {
        s = resolve(items, defs);
    }
    let Some(alts) = s.get("oneOf").and_then(Value::as_array) else {
        return Vec::new();
    };
    alts.iter()
        .filter_map(|a| {
            let a = resolve(a, defs);
            let name = a.get("const").map(|c| c.to_string()).or_else(|| {
                a.get("properties")
                    .and_then(Value::as_object)
                    .filter(|p| p.len() == 1)
                    .and_then(|p| p.keys().next().cloned())
            })?;
            Some(format!("`{name}`: {}", description(a)?))
        })
        .collect()
}

/// A schema's type in words.
fn kind(schema: &Value, defs: &Map<String, Value>, depth: usize) -> String {
    if depth > 8 {
        return "…".into();
    }
    let (schema, optional) = without_null(schema);
    let target = resolve(&schema, defs);
    let base = kind_of(target, defs, depth);
    if optional {
        format!("{base} or null")
    } else {
        base
    }
}

fn kind_of(s: &Value, defs: &Map<String, Value>, depth: usize) -> String {
    if is_table(s) {
        return "table".into();
    }
    if let Some(values) = s.get("enum").and_then(Value::as_array) {
        // (`cell` escapes the `|` for the table.)
        return values
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(" | ");
    }
    if let Some(c) = s.get("const") {
        return c.to_string();
    }
    if let Some(alts) = s
        .get("oneOf")
        .or_else(|| s.get("anyOf"))
        .and_then(Value::as_array)
    {
        let words: Vec<String> = alts
            .iter()
            .map(|a| {
                // An externally tagged variant with data: `{ name = … }`.
                if let Some(props) = resolve(a, defs)
                    .get("properties")
                    .and_then(Value::as_object)
                    && props.len() == 1
                {
                    let (k, v) = props.iter().next().expect("one property");
                    return format!("{{ {k} = {} }}", kind(v, defs, depth + 1));
                }
                kind(a, defs, depth + 1)
            })
            .collect();
        return words.join(" | ");
    }
    match s.get("type").and_then(Value::as_str) {
        Some("integer") => {
            let unsigned = s
                .get("format")
                .and_then(Value::as_str)
                .is_some_and(|f| f.starts_with("uint"))
                || s.get("minimum").and_then(Value::as_f64) == Some(0.0);
            if unsigned { "integer ≥ 0" } else { "integer" }.into()
        }
        Some("number") => "number".into(),
        Some("boolean") => "bool".into(),
        Some("string") => "string".into(),
        Some("array") => {
            let item = s
                .get("items")
                .map(|i| kind(i, defs, depth + 1))
                .or_else(|| {
                    s.get("prefixItems")
                        .and_then(Value::as_array)
                        .and_then(|p| p.first())
                        .map(|i| kind(i, defs, depth + 1))
                })
                .unwrap_or_else(|| "value".into());
            let n = (s.get("minItems"), s.get("maxItems"));
            match n {
                (Some(a), Some(b)) if a == b => format!("{a} × {item}"),
                _ => format!("list of {item}"),
            }
        }
        Some("object") => match s.get("additionalProperties") {
            Some(a) if a.is_object() => format!("map of {}", kind(a, defs, depth + 1)),
            _ => "table".into(),
        },
        Some("null") => "null".into(),
        _ => "value".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The outer config.
    #[derive(serde::Serialize, serde::Deserialize, JsonSchema)]
    #[serde(default)]
    struct Outer {
        /// How many (at least 1).
        count: usize,
        /// The inner table.
        inner: Inner,
        /// Maybe a name.
        name: Option<String>,
        mode: Mode,
        /// Variants without docs: a plain enum.
        level: Level,
    }

    #[derive(serde::Serialize, serde::Deserialize, JsonSchema, Default)]
    #[serde(rename_all = "snake_case")]
    enum Level {
        #[default]
        Low,
        High,
    }

    #[derive(serde::Serialize, serde::Deserialize, JsonSchema, Default)]
    struct Inner {
        /// A rate, see [`Outer`] and [the count](Self::count).
        rate: f64,
        sizes: Vec<usize>,
    }

    /// How it goes.
    #[derive(serde::Serialize, serde::Deserialize, JsonSchema, Default)]
    #[serde(rename_all = "snake_case")]
    enum Mode {
        /// The fast way.
        #[default]
        Fast,
        /// The slow way.
        Slow,
    }

    impl Default for Outer {
        fn default() -> Self {
            Outer {
                count: 3,
                inner: Inner {
                    rate: 0.5,
                    sizes: vec![1, 2],
                },
                name: None,
                mode: Mode::Fast,
                level: Level::Low,
            }
        }
    }

    impl Validate for Outer {
        fn validate(&self, c: &mut Checks) {
            c.at_least("count", self.count, 1);
            c.table("inner", &self.inner);
        }
    }

    impl Validate for Inner {
        fn validate(&self, c: &mut Checks) {
            c.positive_fraction("rate", self.rate);
            c.each_between("sizes", &self.sizes, 1, 9);
        }
    }

    #[test]
    fn a_config_table_lists_every_field_with_its_default_range_and_doc() {
        let md = config_table::<Outer>();
        let rows: Vec<&str> = md.lines().skip(2).collect();
        assert_eq!(
            rows,
            [
                "| `count` | integer ≥ 0 | `3` | at least 1 | How many (at least 1). |",
                "| `inner` | table |  |  | The inner table. |",
                "| `inner.rate` | number | `0.5` | within 0 < x ≤ 1 | A rate, see `Outer` and the count. |",
                "| `inner.sizes` | list of integer ≥ 0 | `[1, 2]` | list at least one value; each item within 1 ..= 9 |  |",
                "| `level` | \"low\" \\| \"high\" | `\"low\"` |  | Variants without docs: a plain enum. |",
                "| `mode` | \"fast\" \\| \"slow\" | `\"fast\"` |  | How it goes. `\"fast\"`: The fast way. `\"slow\"`: The slow way. |",
                "| `name` | string (optional) | unset |  | Maybe a name. |",
            ],
            "{md}"
        );
    }

    #[test]
    fn describing_records_rules_that_pass() {
        let mut c = Checks::describing();
        Outer::default().validate(&mut c);
        assert!(c.problems().is_empty());
        assert_eq!(c.rules()[0], ("count".into(), "must be at least 1".into()));
        assert_eq!(unindexed("inner.sizes[1]"), "inner.sizes[]");
    }
}
