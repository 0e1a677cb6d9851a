//! The README and the guide cannot drift from the program: every config key is documented, and
//! every subcommand they show exists.

const README: &str = include_str!("../README.md");
const GUIDE: &str = include_str!("../docs/guide.md");

#[test]
fn every_config_key_is_in_the_reference_table() {
    // Every key of the effective config, the optional ones set so that they are written too.
    let mut c = lodestar_pipeline::Config::default_pipeline();
    c.evaluation.rrt_star_seconds = Some(1.0);
    c.evaluation.range = Some(1.0);
    let config: toml::Table = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
    let mut keys = 0;
    for (section, table) in &config {
        for key in table.as_table().unwrap().keys() {
            let row = format!("| `{section}.{key}` |");
            assert!(GUIDE.contains(&row), "docs/guide.md's config reference lacks {section}.{key}");
            keys += 1;
        }
    }
    assert!(keys > 70, "{keys} keys");
    // The embedded default shown in the guide is the file itself.
    let shown = GUIDE.split("```toml\n").nth(1).and_then(|s| s.split("```").next()).unwrap_or_default();
    assert_eq!(shown, include_str!("../pipeline/default.toml"), "docs/guide.md's copy of pipeline/default.toml");
}

#[test]
fn every_cli_line_in_the_readme_and_the_guide_parses() {
    // Lines of the CLI block start with `lodestar SUBCOMMAND`; ask the binary for each one's help.
    let mut seen = 0;
    for line in README.lines().chain(GUIDE.lines()).filter(|l| l.starts_with("lodestar ")) {
        let words: Vec<&str> =
            line.split_whitespace().skip(1).take_while(|w| !w.starts_with('-') && !w.starts_with('[')).collect();
        let sub: Vec<&str> =
            words.into_iter().take_while(|w| w.chars().all(|c| c.is_ascii_lowercase() || c == '-')).collect();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_lodestar")).args(&sub).arg("--help").output().unwrap();
        assert!(out.status.success(), "the docs show `lodestar {}` but it does not exist", sub.join(" "));
        seen += 1;
    }
    assert!(seen >= 6);
}
