//! Reading `scene.toml`: TOML → [`Scene`], with errors that name the file, the table and the
//! field, and suggest the closest known name for a misspelt key or method.

use std::path::Path;

use super::{Scene, SceneError, SceneSource};

/// Reads and validates a scene file. Relative paths inside it resolve against its directory.
pub fn from_toml_file(path: &Path) -> Result<Scene, SceneError> {
    let text = std::fs::read_to_string(path)
        .map_err(|error| SceneError::Io { path: path.to_path_buf(), error })?;
    from_toml_str(&text, SceneSource { file: Some(path.to_path_buf()) })
}

/// Parses and validates scene text; `source` names it in errors and anchors relative paths.
pub fn from_toml_str(text: &str, source: SceneSource) -> Result<Scene, SceneError> {
    let file = source.display_name();
    let deserializer = toml::Deserializer::parse(text).map_err(|e| syntax_error(&file, text, &e, ""))?;
    let mut scene: Scene = serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let location = table_and_field(&e.path().to_string());
        syntax_error(&file, text, e.inner(), &location)
    })?;
    scene.source = source;
    scene.validate()?;
    Ok(scene)
}

/// Turns `material[0].yeild_stress` into `[[material]] #1 field `yeild_stress`: `.
fn table_and_field(path: &str) -> String {
    if path.is_empty() || path == "." {
        return String::new();
    }
    let mut table = String::new();
    let mut parts: Vec<&str> = path.split('.').collect();
    let field = parts.pop().unwrap_or_default();
    for part in parts {
        if let Some((name, index)) = part.split_once('[') {
            let index: usize = index.trim_end_matches(']').parse().unwrap_or(0);
            table.push_str(&format!("[[{name}]] #{} ", index + 1));
        } else {
            table.push_str(&format!("[{part}] "));
        }
    }
    let (field, table) = match field.split_once('[') {
        Some((name, index)) => {
            let index: usize = index.trim_end_matches(']').parse().unwrap_or(0);
            (name.to_owned(), format!("{table}[[{name}]] #{} ", index + 1))
        }
        None => (field.to_owned(), table),
    };
    format!("{table}field `{field}`: ")
}

fn syntax_error(file: &str, text: &str, error: &toml::de::Error, location: &str) -> SceneError {
    let mut message = error.message().trim().to_owned();
    if let Some(suggestion) = suggestion(&message) {
        message.push_str(&format!("; did you mean `{suggestion}`?"));
    }
    if let Some(span) = error.span() {
        let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
        message.push_str(&format!(" (line {line})"));
    }
    SceneError::Syntax { file: file.to_owned(), location: location.to_owned(), message }
}

/// For serde's "unknown field `x`, expected one of `a`, `b`" and "unknown variant `x`,
/// expected `a` or `b`" messages: the expected name closest to the unknown one.
fn suggestion(message: &str) -> Option<String> {
    let rest = message.strip_prefix("unknown field ").or_else(|| message.strip_prefix("unknown variant "))?;
    let mut quoted = rest.split('`').skip(1).step_by(2);
    let unknown = quoted.next()?;
    quoted
        .map(|candidate| (strsim::damerau_levenshtein(unknown, candidate), candidate))
        .filter(|(distance, candidate)| *distance <= 2.max(candidate.len() / 3))
        .min()
        .map(|(_, candidate)| candidate.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggests_the_closest_field() {
        let text = "[scene]\nparticle_spacing = 0.01\nframs = 3\n";
        let err = from_toml_str(text, SceneSource::default()).unwrap_err().to_string();
        assert!(err.contains("did you mean `frames`"), "{err}");
        assert!(err.contains("[scene]"), "{err}");
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn suggests_the_closest_method() {
        let text = "[scene]\nparticle_spacing = 0.01\n[solver]\npressure = \"wcsp\"\n";
        let err = from_toml_str(text, SceneSource::default()).unwrap_err().to_string();
        assert!(err.contains("did you mean `wcsph`"), "{err}");
        assert!(err.contains("[solver] field `pressure`"), "{err}");
    }

    #[test]
    fn names_the_array_table_entry() {
        let text = "[scene]\nparticle_spacing = 0.01\n[[material]]\nname = \"a\"\n[[material]]\nname = \"b\"\nyeild_stress = 3.0\n";
        let err = from_toml_str(text, SceneSource::default()).unwrap_err().to_string();
        assert!(err.contains("[[material]] #2"), "{err}");
        assert!(err.contains("did you mean `yield_stress`"), "{err}");
    }
}
