//! The crate layering: mapper and localizer depend on formats, never on each other.

use priormap_tests::repo_root;

fn manifest(krate: &str) -> String {
    std::fs::read_to_string(repo_root().join(krate).join("Cargo.toml")).unwrap()
}

fn sources(krate: &str) -> Vec<(String, String)> {
    fn walk(dir: &std::path::Path, out: &mut Vec<(String, String)>) {
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push((
                    p.display().to_string(),
                    std::fs::read_to_string(&p).unwrap(),
                ));
            }
        }
    }
    let mut out = Vec::new();
    walk(&repo_root().join(krate), &mut out);
    out
}

#[test]
fn mapper_and_localizer_never_depend_on_each_other() {
    for (krate, forbidden) in [("mapper", "localizer"), ("localizer", "mapper")] {
        let toml = manifest(krate);
        assert!(
            !toml.contains(&format!("priormap-{forbidden}")),
            "{krate}/Cargo.toml names priormap-{forbidden}"
        );
        assert!(
            toml.contains("priormap-formats"),
            "{krate} should build on formats"
        );
        for (path, text) in sources(krate) {
            assert!(
                !text.contains(&format!("priormap_{forbidden}")),
                "{path} uses priormap_{forbidden}"
            );
        }
    }
    let formats = manifest("formats");
    for other in ["mapper", "localizer", "priormap ="] {
        assert!(
            !formats.contains(&format!("priormap-{other}")),
            "formats must depend on no other priormap crate"
        );
    }
}
