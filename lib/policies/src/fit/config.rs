//! A learned policy's config file: its fields and an optional `[grid]`,
//! each field checked against its range, and the fields its policy does
//! not read refused (one error naming the file and every bad field).

use std::path::Path;

use anyhow::{Result, anyhow};

use super::PolicyKind;

/// Reads `path` (or the defaults, with none) as the config `C` and grid
/// `G` of `policy`. A field of [`PolicyKind::unread_fields`], in the table
/// or its grid, is a bad field with its reason.
pub fn load_policy_config<C, G>(path: Option<&Path>, policy: PolicyKind) -> Result<(C, G)>
where
    C: Default + serde::de::DeserializeOwned + activetouch_config::Validate,
    G: Default + serde::de::DeserializeOwned + activetouch_config::Validate,
{
    let Some(p) = path else {
        return Ok((C::default(), G::default()));
    };
    let text =
        std::fs::read_to_string(p).map_err(|e| anyhow!("cannot read {}: {e}", p.display()))?;
    let mut table: toml::Table = text
        .parse()
        .map_err(|e| anyhow!("{}: not valid TOML: {e}", p.display()))?;
    let mut checks = activetouch_config::Checks::new();
    for (field, why) in policy.unread_fields() {
        let given = [
            (field.to_string(), table.get(*field)),
            (
                format!("grid.{field}"),
                table.get("grid").and_then(|g| g.get(field)),
            ),
        ];
        for (name, value) in given {
            if let Some(v) = value {
                checks.fail(&name, v, &format!("{why}: remove it"));
            }
        }
    }
    if !checks.problems().is_empty() {
        return Err(checks.into_result(p).unwrap_err().into());
    }
    let grid = match table.remove("grid") {
        Some(g) => g
            .try_into()
            .map_err(|e| anyhow!("{}: [grid]: {e}", p.display()))?,
        None => G::default(),
    };
    let config: C = toml::Value::Table(table)
        .try_into()
        .map_err(|e| anyhow!("{}: {e}", p.display()))?;
    config.validate(&mut checks);
    checks.table("grid", &grid);
    checks.into_result(p)?;
    Ok((config, grid))
}
