//! Finding and reading a scenario.

use anyhow::{Context, Result};
use scenario::Loaded;
use std::path::Path;

/// `KEY=VALUE` for `--set` (KEY a TOML path as in `sweep --vary`, VALUE one TOML value).
pub fn parse_set(s: &str) -> std::result::Result<(String, String), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected KEY=VALUE (a TOML path and a TOML value)"))?;
    let (k, v) = (k.trim(), v.trim());
    if k.is_empty() || v.is_empty() {
        return Err(format!("`{s}`: expected KEY=VALUE"));
    }
    // (One value: a second line would be taken for another key of the table and dropped.)
    if s.contains(['\n', '\r']) {
        return Err(format!(
            "`{}`: one KEY=VALUE per --set, on one line (give --set again for another key)",
            s.escape_debug()
        ));
    }
    Ok((k.to_string(), v.to_string()))
}

/// [`load`], then the `--set` edits, in order (the same TOML paths as `sweep --vary`). The
/// edited text is the scenario's text from then on (`scenario.toml` records it).
pub fn load_with(config: Option<&str>, sets: &[(String, String)]) -> Result<Loaded> {
    let loaded = load(config)?;
    if sets.is_empty() {
        return Ok(loaded);
    }
    let text = crate::experiment::point_text(&loaded.text, sets)?;
    let what = sets
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(", ");
    Ok(scenario::parse_rewritten(
        &text,
        &format!("{} [--set {what}]", loaded.source),
    )?)
}

/// The largest scenario file read (a 10,000-node graph given edge by edge is a few MB).
const MAX_SCENARIO_BYTES: u64 = 64 << 20;

/// The file's text, refused past [`MAX_SCENARIO_BYTES`]: `check /dev/zero` read until the
/// machine's 24 GB were gone.
fn read_capped(path: &Path) -> Result<String> {
    use std::io::Read;
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        // Worded as for a bare name that is neither a file nor embedded ([`load`]): it read
        // "reading t/x.toml: No such file or directory (os error 2)".
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            anyhow::bail!("{}: no such file", path.display())
        }
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut bytes = Vec::new();
    file.take(MAX_SCENARIO_BYTES + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("reading {}", path.display()))?;
    anyhow::ensure!(
        bytes.len() as u64 <= MAX_SCENARIO_BYTES,
        "{}: over {} MiB, too large for a scenario file (is it one?)",
        path.display(),
        MAX_SCENARIO_BYTES >> 20
    );
    String::from_utf8(bytes).with_context(|| format!("reading {}: not UTF-8 text", path.display()))
}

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
        let text = read_capped(path)?;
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

#[cfg(test)]
mod tests {
    use super::{load_with, parse_set};

    /// One KEY=VALUE per `--set`: a second line was taken for another key and dropped.
    #[test]
    fn a_set_takes_one_line() {
        assert_eq!(
            parse_set("channel.p = 0.2"),
            Ok(("channel.p".into(), "0.2".into()))
        );
        for bad in [
            "rounds=5\nseed=3",
            "rounds=5\r\nseed=3",
            "rounds",
            "=1",
            "x=",
        ] {
            assert!(parse_set(bad).is_err(), "{bad:?}");
        }
        assert!(parse_set("rounds=5\nseed=3")
            .unwrap_err()
            .contains("one line"));
    }

    /// A value with brackets that is not TOML is named as such (taken as a string, it was
    /// reported as "invalid type: string, expected a sequence"); a bare word is a string.
    #[test]
    fn a_broken_value_is_named_and_a_bare_word_is_a_string() {
        let set = |k: &str, v: &str| load_with(None, &[(k.to_string(), v.to_string())]);
        for (k, v, says) in [
            (
                "system.x0",
                "[1, 2, 0.5",
                "`[1, 2, 0.5` is not a TOML value: invalid array",
            ),
            (
                "graph",
                "{kind=\"complete\"",
                "is not a TOML value: invalid inline table",
            ),
            ("name", "\"abc", "is not a TOML value"),
        ] {
            let e = format!("{:#}", set(k, v).expect_err("refused"));
            assert!(e.contains(says) && e.starts_with(k), "{e}");
        }
        let l = set("adversary[0].strategy", "silent").expect("a bare word");
        assert_eq!(l.scenario.adversaries[0].1.name(), "silent");
    }
}
