//! A benchmark's figures printed, and written as JSON beside them when asked.

use std::path::Path;

use serde::Serialize;

/// Prints `table` and writes `report` as JSON to `json`, when given.
pub fn print(table: &str, report: &impl Serialize, json: Option<&Path>) -> anyhow::Result<()> {
    print!("{table}");
    write_json(json, report)
}

/// Writes `value` as pretty JSON to `path`, when given.
pub fn write_json(path: Option<&Path>, value: &impl Serialize) -> anyhow::Result<()> {
    if let Some(path) = path {
        std::fs::write(path, serde_json::to_string_pretty(value)?)?;
    }
    Ok(())
}
