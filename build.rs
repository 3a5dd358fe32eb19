//! Embeds the commit this binary is built from, and whether its tracked
//! files differed from it, so that a policy card names the code that
//! trained it rather than whatever is checked out when `train` runs
//! (docs/learning.md, "Lineage").

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn main() {
    let commit = git(&["rev-parse", "--short=12", "HEAD"]);
    let dirty = match git(&["status", "--porcelain", "--untracked-files=no"]) {
        Some(s) if commit.is_some() => {
            if s.is_empty() {
                "false"
            } else {
                "true"
            }
        }
        _ => "unknown",
    };
    println!(
        "cargo:rustc-env=NAVBRIDGE_BUILD_COMMIT={}",
        commit.as_deref().unwrap_or("unknown")
    );
    println!("cargo:rustc-env=NAVBRIDGE_BUILD_DIRTY={dirty}");
    // Again when the commit moves (HEAD, its branch, the index a commit
    // rewrites) or the sources change (dirty); not for docs or results.
    // `--git-path` finds them in a worktree too; only files that exist are
    // named, since cargo reruns a build script for a missing one every time
    // (a branch whose ref is packed has no file of its own).
    let head_ref = git(&["symbolic-ref", "-q", "HEAD"]);
    let names = ["HEAD", "index", "packed-refs"]
        .into_iter()
        .map(str::to_string)
        .chain(head_ref);
    for name in names {
        if let Some(path) = git(&["rev-parse", "--git-path", &name]) {
            if std::path::Path::new(&path).exists() {
                println!("cargo:rerun-if-changed={path}");
            }
        }
    }
    for p in ["src", "Cargo.toml", "Cargo.lock", "build.rs"] {
        println!("cargo:rerun-if-changed={p}");
    }
}
