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
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/HEAD");
        println!("cargo:rerun-if-changed={dir}/index");
        if let Some(head) = git(&["symbolic-ref", "-q", "HEAD"]) {
            println!("cargo:rerun-if-changed={dir}/{head}");
        }
    }
    for p in ["src", "Cargo.toml", "Cargo.lock", "build.rs"] {
        println!("cargo:rerun-if-changed={p}");
    }
}
