//! Finding and reading a scenario.

use anyhow::{Context, Result};
use scenario::Loaded;
use std::path::Path;

/// `None`: the embedded quickstart. A path that exists: that file. Otherwise, for a bare
/// name (`quickstart`, `quickstart.toml`, `configs/quickstart.toml`), the embedded scenario of
/// that name.
pub fn load(config: Option<&str>) -> Result<Loaded> {
    let Some(arg) = config else {
        let text =
            scenario::embedded("quickstart").context("the embedded quickstart is missing")?;
        return Ok(scenario::parse(text, "configs/quickstart.toml (embedded)")?);
    };
    let path = Path::new(arg);
    // Only a bare name (or `configs/NAME.toml`) may fall back to an embedded scenario: a
    // mistyped directory must not silently run another experiment.
    let bare = !arg.contains('/') || (arg.starts_with("configs/") && arg.matches('/').count() == 1);
    if path.exists() || !bare {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        return Ok(scenario::parse(&text, &path.display().to_string())?);
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match scenario::embedded(&stem) {
        Some(text) => Ok(scenario::parse(
            text,
            &format!("configs/{stem}.toml (embedded)"),
        )?),
        None => {
            let names: Vec<&str> = scenario::EMBEDDED.iter().map(|(n, _)| *n).collect();
            anyhow::bail!(
                "{arg}: no such file, and no embedded scenario of that name (embedded: {})",
                names.join(", ")
            )
        }
    }
}
