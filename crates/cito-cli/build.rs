//! Records the git commit the binary is built from as `CITO_GIT_REVISION` (written to
//! every output's `cito.git_revision`). `CITO_GIT_REVISION` in the build environment
//! wins (a pinned value lets two builds of different commits be compared byte for
//! byte); outside a git checkout the revision is `unknown`.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (!s.is_empty()).then_some(s)
}

/// Rebuild when HEAD moves: the HEAD file, the branch it names, the packed refs
/// (only files that exist: a missing one would rerun this script on every build).
fn watch_git_refs() {
    let mut watched = vec![git(&["rev-parse", "--git-path", "HEAD"])];
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watched.push(git(&["rev-parse", "--git-path", &branch]));
    }
    watched.push(git(&["rev-parse", "--git-path", "packed-refs"]));
    for path in watched.into_iter().flatten() {
        if std::path::Path::new(&path).exists() {
            println!("cargo:rerun-if-changed={path}");
        }
    }
}

fn main() {
    println!("cargo:rerun-if-env-changed=CITO_GIT_REVISION");
    let pinned = std::env::var("CITO_GIT_REVISION")
        .ok()
        .filter(|s| !s.is_empty());
    let revision = match pinned {
        Some(r) => r,
        None => {
            watch_git_refs();
            git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into())
        }
    };
    println!("cargo:rustc-env=CITO_GIT_REVISION={revision}");
}
