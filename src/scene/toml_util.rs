//! Turning TOML parse errors into one line with line and column.

/// "line L, column C: message" for a TOML error in `text`.
pub fn toml_error(text: &str, e: &toml::de::Error) -> String {
    let msg = e.message().trim().to_string();
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let start = before.rfind('\n').map_or(0, |i| i + 1);
            let col = before.len() - start + 1;
            let text_line = text[start..].lines().next().unwrap_or("").trim();
            if text_line.is_empty() || text_line.chars().count() > 80 {
                format!("line {line}, column {col}: {msg}")
            } else {
                format!("line {line}, column {col} (`{text_line}`): {msg}")
            }
        }
        None => msg,
    }
}

/// Sets `key` (dotted path, e.g. `pm.nearest` or `model.layer.living_epidermis.melanin`) in `doc` to
/// `value`, read as a TOML value (`3000`, `0.1`, `"mesh"`, `[1, 2]`) or, failing that, as a bare
/// string (`mesh`). Missing tables on the way are created; a path through a non-table is an
/// error naming the key.
pub fn set_path(doc: &mut toml::Table, key: &str, value: &str) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').map(str::trim).collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("`{key}` is not a dotted key"));
    }
    if value.contains(['\n', '\r']) {
        return Err(format!(
            "`{key}`: the value must be one TOML value on one line"
        ));
    }
    let parsed: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(t) if t.len() > 1 => {
            return Err(format!("`{key}`: the value must be one TOML value"));
        }
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(value.to_string())),
        Err(_) => toml::Value::String(value.trim().to_string()),
    };
    let (last, path) = parts
        .split_last()
        .ok_or_else(|| format!("`{key}` is empty"))?;
    let mut table = doc;
    for p in path {
        let entry = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = entry
            .as_table_mut()
            .ok_or_else(|| format!("`{key}`: `{p}` is not a table"))?;
    }
    table.insert(last.to_string(), parsed);
    Ok(())
}

/// Splits `KEY=VALUE`.
pub fn split_assignment(s: &str) -> Result<(&str, &str), String> {
    s.split_once('=')
        .map(|(k, v)| (k.trim(), v.trim()))
        .ok_or_else(|| format!("`{s}` is not KEY=VALUE"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_nested_keys_and_types() {
        let mut t: toml::Table = toml::from_str("[pm]\nnearest = 3\n").unwrap();
        set_path(&mut t, "pm.nearest", "3000").unwrap();
        set_path(&mut t, "render.geometry", "voxel").unwrap();
        set_path(&mut t, "model.layer.living_epidermis.melanin", "0.08").unwrap();
        assert_eq!(t["pm"]["nearest"].as_integer(), Some(3000));
        assert_eq!(t["render"]["geometry"].as_str(), Some("voxel"));
        assert_eq!(
            t["model"]["layer"]["living_epidermis"]["melanin"].as_float(),
            Some(0.08)
        );
        assert!(set_path(&mut t, "pm.nearest.x", "1").is_err());
        assert!(set_path(&mut t, "pm..x", "1").is_err());
        assert!(split_assignment("pm.nearest").is_err());
    }
}
