//! Code from outside Pisces that a configuration runs (`type = "plugin"` loads a shared
//! library, `type = "program"` runs a command): the notice printed before it runs, and the
//! SHA-256 of its files, recorded in the run's `config.toml` and so in the resume fingerprint.

use super::bad_input;
use super::config::LoadedConfig;
use pisces_core::BuildContext;
use pisces_core::model::ExternalCode;
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::Path;

/// Starts every line of the record in `config.toml`.
const PREFIX: &str = "# code: ";

/// The external code of the configuration's model or target, announced on stderr (even with
/// `--quiet`: a configuration that runs code must never do it silently); `None` when none.
pub fn announce(cfg: &LoadedConfig, ctx: &BuildContext) -> anyhow::Result<Option<ExternalCode>> {
    let pc = cfg.problem_config()?;
    let code = pc.model.and_then(|m| m.external_code(ctx)).or_else(|| pc.target.and_then(|t| t.external_code(ctx)));
    if let Some(c) = &code {
        super::eprint_line(&format!("pisces: {}", c.description));
    }
    Ok(code)
}

/// The lines that record the SHA-256 of every file of `code`, appended to the configuration
/// text (empty without code, so that other fingerprints stay as they were). On `--resume`,
/// a record in `out/config.toml` that differs is refused, naming the file that changed.
pub fn record(code: Option<&ExternalCode>, out: &Path, resume: bool) -> anyhow::Result<String> {
    let Some(code) = code else { return Ok(String::new()) };
    let mut lines = Vec::new();
    for f in &code.files {
        let digest = sha256_file(&f.path)
            .map_err(|e| bad_input(format!("cannot read {} ({}) to fingerprint it: {e}", f.path.display(), f.role)))?;
        lines.push(format!("{PREFIX}{} {digest} {}", f.role, f.name));
    }
    if resume {
        check_unchanged(out, &lines)?;
    }
    let mut text = String::from(
        "\n# The code this run runs, by SHA-256 (the resume fingerprint covers it; see docs/plugins.md):\n",
    );
    if lines.is_empty() {
        text.push_str(&format!("{PREFIX}none of its files named in the configuration\n"));
    }
    for l in &lines {
        text.push_str(l);
        text.push('\n');
    }
    Ok(text)
}

/// Refuse a resume whose code files differ from those `out/config.toml` recorded (a run
/// directory without a record is left to the fingerprint check).
fn check_unchanged(out: &Path, lines: &[String]) -> anyhow::Result<()> {
    let Ok(old) = std::fs::read_to_string(out.join(super::output::CONFIG)) else { return Ok(()) };
    let old: Vec<&str> = old.lines().filter(|l| l.starts_with(PREFIX)).collect();
    if old.is_empty() || old == lines.iter().map(String::as_str).collect::<Vec<_>>() {
        return Ok(());
    }
    // "ROLE DIGEST NAME" → (ROLE NAME, DIGEST)
    let split = |l: &str| {
        let rest = l.trim_start_matches(PREFIX);
        let mut it = rest.splitn(3, ' ');
        let (role, digest, name) = (it.next().unwrap_or(""), it.next().unwrap_or(""), it.next().unwrap_or(""));
        (format!("{role} {name}"), digest.to_string())
    };
    let before: Vec<(String, String)> = old.iter().map(|l| split(l)).collect();
    let mut changes = Vec::new();
    for l in lines {
        let (what, digest) = split(l);
        match before.iter().find(|(w, _)| *w == what) {
            Some((_, d)) if *d != digest => {
                changes.push(format!("the {what} changed (SHA-256 {} then, {} now)", short(d), short(&digest)))
            }
            Some(_) => {}
            None => changes.push(format!("the {what} is new")),
        }
    }
    for (what, _) in &before {
        if !lines.iter().any(|l| split(l).0 == *what) {
            changes.push(format!("the {what} is no longer used"));
        }
    }
    Err(bad_input(format!(
        "--resume: {}: the model's code is not the code the run began with: {}; the results so far came \
         from the old code and cannot be continued with the new one; use --force to start over, or another --out",
        out.display(),
        changes.join("; ")
    )))
}

fn short(digest: &str) -> &str {
    &digest[..digest.len().min(12)]
}

/// SHA-256 of a file, read in blocks (an executable may be large).
fn sha256_file(path: &Path) -> std::io::Result<String> {
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pisces_core::model::CodeFile;

    #[test]
    fn a_changed_file_is_named_on_resume() {
        let dir = tempfile::tempdir().unwrap();
        let lib = dir.path().join("v.so");
        std::fs::write(&lib, b"old").unwrap();
        let code = ExternalCode {
            description: "loading plug-in library v.so".into(),
            files: vec![CodeFile { role: "library".into(), name: "v.so".into(), path: lib.clone() }],
        };
        let out = dir.path().join("out");
        std::fs::create_dir(&out).unwrap();
        let text = record(Some(&code), &out, true).unwrap();
        assert!(text.contains("# code: library ") && text.contains(" v.so\n"), "{text}");
        std::fs::write(out.join(super::super::output::CONFIG), format!("[model]\n{text}")).unwrap();
        assert_eq!(record(Some(&code), &out, true).unwrap(), text);
        std::fs::write(&lib, b"new").unwrap();
        let e = record(Some(&code), &out, true).unwrap_err();
        assert_eq!(super::super::exit_code(&e), 2);
        assert!(format!("{e}").contains("the library v.so changed"), "{e}");
        // Without --resume, or without code, nothing is checked; no code, no record.
        assert!(record(Some(&code), &out, false).is_ok());
        assert_eq!(record(None, &out, true).unwrap(), "");
    }
}
