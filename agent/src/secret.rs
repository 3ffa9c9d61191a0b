//! The deployment's shared secret: 32 bytes in a file only its owner can read, given to
//! every agent and to the orchestrator. It is the Noise pre-shared key of every session.

use std::path::Path;

/// The secret's length.
pub const LEN: usize = 32;

/// A loaded secret; its bytes are wiped when it is dropped.
pub struct Secret {
    key: [u8; LEN],
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(..)")
    }
}

impl Drop for Secret {
    fn drop(&mut self) {
        secest_ipc::wire::wipe(&mut self.key);
    }
}

impl Secret {
    pub fn from_bytes(key: [u8; LEN]) -> Self {
        Self { key }
    }

    pub(crate) fn key(&self) -> &[u8; LEN] {
        &self.key
    }

    /// Reads a secret file: 32 raw bytes, or 64 hexadecimal digits (a trailing newline
    /// allowed). Refused when missing, not a regular file, readable or writable by group or
    /// others, or of another length; each error names the file and what is wrong.
    pub fn load(path: &Path) -> Result<Self, String> {
        use std::io::Read;
        use std::os::unix::fs::PermissionsExt;
        let shown = path.display();
        let mut file =
            std::fs::File::open(path).map_err(|e| format!("the secret file {shown}: {e}"))?;
        let meta = file
            .metadata()
            .map_err(|e| format!("the secret file {shown}: {e}"))?;
        if !meta.is_file() {
            return Err(format!("the secret file {shown} is not a regular file"));
        }
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(format!(
                "the secret file {shown} has mode {mode:03o}: group and others must have no access to it (chmod 600 {shown})"
            ));
        }
        // Read at most a little more than the longest form: a huge file is refused, not read.
        let mut buf = Vec::with_capacity(2 * LEN + 2);
        (&mut file)
            .take(2 * LEN as u64 + 2)
            .read_to_end(&mut buf)
            .map_err(|e| format!("reading the secret file {shown}: {e}"))?;
        let parsed = parse(&buf);
        secest_ipc::wire::wipe(&mut buf);
        parsed
            .map(Self::from_bytes)
            .map_err(|why| format!("the secret file {shown}: {why}"))
    }

    /// Writes a new secret from the OS's randomness to `path` (64 hex digits and a newline),
    /// mode 0600; refuses to replace an existing file.
    pub fn generate(path: &Path) -> Result<(), String> {
        use rand::TryRngCore;
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let mut key = [0u8; LEN];
        rand::rngs::OsRng
            .try_fill_bytes(&mut key)
            .map_err(|e| format!("drawing a secret from the OS: {e}"))?;
        let mut text: String = key.iter().map(|b| format!("{b:02x}")).collect();
        text.push('\n');
        secest_ipc::wire::wipe(&mut key);
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)
            .map_err(|e| format!("creating {}: {e}", path.display()))?;
        let r = f
            .write_all(text.as_bytes())
            .map_err(|e| format!("writing {}: {e}", path.display()));
        // SAFETY: the bytes are ASCII hex digits before and zeros after, valid UTF-8 both.
        secest_ipc::wire::wipe(unsafe { text.as_bytes_mut() });
        r
    }
}

fn parse(buf: &[u8]) -> Result<[u8; LEN], String> {
    let mut key = [0u8; LEN];
    if buf.len() == LEN {
        key.copy_from_slice(buf);
        return Ok(key);
    }
    let text = buf.strip_suffix(b"\n").unwrap_or(buf);
    let text = text.strip_suffix(b"\r").unwrap_or(text);
    if text.len() != 2 * LEN {
        return Err(format!(
            "{} bytes: expected {LEN} raw bytes or {} hexadecimal digits (make one with `secest-agent keygen FILE`)",
            buf.len(),
            2 * LEN
        ));
    }
    for (i, pair) in text.chunks(2).enumerate() {
        let digit = |c: u8| (c as char).to_digit(16);
        match (digit(pair[0]), digit(pair[1])) {
            (Some(h), Some(l)) => key[i] = (h * 16 + l) as u8,
            _ => return Err(format!("not hexadecimal at byte {}", 2 * i)),
        }
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("secest-agent-secret-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join(name);
        let _ = std::fs::remove_file(&p);
        p
    }

    #[test]
    fn generated_secrets_load_and_bad_files_are_refused_clearly() {
        let p = scratch("good");
        Secret::generate(&p).unwrap();
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o600
        );
        let a = Secret::load(&p).unwrap();
        assert!(Secret::generate(&p).is_err(), "an existing file is kept");
        // Raw bytes work too, and give the same key as their hex form.
        let raw = scratch("raw");
        std::fs::write(&raw, a.key()).unwrap();
        std::fs::set_permissions(&raw, std::fs::Permissions::from_mode(0o400)).unwrap();
        assert_eq!(Secret::load(&raw).unwrap().key(), a.key());

        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
        let e = Secret::load(&p).unwrap_err();
        assert!(e.contains("mode 640") && e.contains("chmod 600"), "{e}");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o604)).unwrap();
        assert!(Secret::load(&p).unwrap_err().contains("mode 604"));

        let short = scratch("short");
        std::fs::write(&short, b"abc\n").unwrap();
        std::fs::set_permissions(&short, std::fs::Permissions::from_mode(0o600)).unwrap();
        let e = Secret::load(&short).unwrap_err();
        assert!(e.contains("4 bytes") && e.contains("keygen"), "{e}");
        let nothex = scratch("nothex");
        std::fs::write(&nothex, [b'z'; 64]).unwrap();
        std::fs::set_permissions(&nothex, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert!(Secret::load(&nothex)
            .unwrap_err()
            .contains("not hexadecimal"));

        let e = Secret::load(&scratch("missing")).unwrap_err();
        assert!(e.contains("missing") && e.contains("No such file"), "{e}");
        let dir = p.parent().unwrap();
        std::fs::remove_dir_all(dir).unwrap();
    }
}
