//! Shared by the host's integration tests: where the built components and plugins are.
#![allow(dead_code)]

use std::path::PathBuf;

/// `$VAR`, else `target/FOLDER` of the workspace.
fn built(var: &str, folder: &str) -> PathBuf {
    std::env::var_os(var)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target").join(folder))
}

/// `$MULLIGAN_COMPONENTS/NAME.wasm` (else the workspace's `target/components/`); fails (never
/// skips) with the command to build it when it is missing.
pub fn component(name: &str) -> PathBuf {
    let path = built("MULLIGAN_COMPONENTS", "components").join(format!("{name}.wasm"));
    assert!(path.exists(), "{} is missing: run `cargo xtask build-components` (or `cargo xtask test`)", path.display());
    path
}

/// The planner component.
pub fn component_path() -> PathBuf {
    component("planner")
}

/// `$MULLIGAN_PLUGINS` (else the workspace's `target/plugins/`), checked to hold the plugins.
pub fn plugins_dir() -> PathBuf {
    let dir = built("MULLIGAN_PLUGINS", "plugins");
    assert!(
        dir.join("square-broad").join("plugin.toml").exists(),
        "{} has no installed plugins: run `cargo xtask build-components` (or `cargo xtask test`)",
        dir.display()
    );
    dir
}

/// Whether `bytes` is a component, and the names its outermost component imports. Nested
/// modules and components start with a Version payload and close with End; only the outermost
/// component's imports are what a host must provide.
pub fn component_imports(bytes: &[u8]) -> (bool, Vec<String>) {
    let (mut imports, mut saw_component, mut depth) = (Vec::new(), false, 0);
    for payload in wasmparser::Parser::new(0).parse_all(bytes) {
        match payload.expect("valid component") {
            wasmparser::Payload::Version { encoding, .. } => {
                depth += 1;
                saw_component |= depth == 1 && encoding == wasmparser::Encoding::Component;
            }
            wasmparser::Payload::End(_) => depth -= 1,
            wasmparser::Payload::ComponentImportSection(section) if depth == 1 => {
                for import in section {
                    imports.push(import.expect("valid import").name.name.to_string());
                }
            }
            _ => {}
        }
    }
    (saw_component, imports)
}
