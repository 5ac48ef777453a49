//! The front door stays a front door: README.md and docs/results.md within their line
//! budgets, and every relative link in README.md and under docs/ (images included)
//! pointing at a file that exists, with `#anchor`s into markdown files matching a heading.

use std::path::{Path, PathBuf};

const README_MAX_LINES: usize = 150;
const RESULTS_MAX_LINES: usize = 300;

fn root() -> PathBuf {
    cpgrl_e2e::workspace()
}

fn markdown_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "md") {
                out.push(p);
            }
        }
    }
    let mut v = vec![root().join("README.md")];
    walk(&root().join("docs"), &mut v);
    walk(&root().join("configs"), &mut v);
    v.sort();
    v
}

/// GitHub's heading anchor: lower case, punctuation dropped, spaces to dashes.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == '-' || *c == ' ' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The text outside fenced code blocks and inline code spans.
fn prose(text: &str) -> String {
    let mut out = String::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            let mut in_code = false;
            for c in line.chars() {
                if c == '`' {
                    in_code = !in_code;
                } else if !in_code {
                    out.push(c);
                }
            }
            out.push('\n');
        }
    }
    out
}

/// The headings outside fenced code blocks (inline code kept as text).
fn headings(text: &str) -> Vec<String> {
    let mut fenced = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced && line.starts_with('#') {
            out.push(line.trim_start_matches('#').replace('`', ""));
        }
    }
    out
}

/// `(target)` of every `[text](target)` / `![alt](target)` that is not a URL.
fn relative_links(text: &str) -> Vec<String> {
    let p = prose(text);
    let mut links = Vec::new();
    let mut rest = p.as_str();
    while let Some(i) = rest.find("](") {
        rest = &rest[i + 2..];
        let Some(j) = rest.find(')') else { break };
        let target = rest[..j]
            .split_whitespace()
            .next()
            .unwrap_or("")
            .to_string();
        rest = &rest[j..];
        if target.is_empty() || target.contains("://") || target.starts_with("mailto:") {
            continue;
        }
        links.push(target);
    }
    links
}

#[test]
fn readme_and_results_stay_within_their_line_budgets() {
    for (file, max) in [
        ("README.md", README_MAX_LINES),
        ("docs/results.md", RESULTS_MAX_LINES),
    ] {
        let n = std::fs::read_to_string(root().join(file))
            .unwrap()
            .lines()
            .count();
        assert!(n <= max, "{file} has {n} lines (budget {max})");
    }
}

#[test]
fn every_relative_link_in_the_docs_resolves() {
    let mut broken = Vec::new();
    let mut checked = 0;
    for file in markdown_files() {
        let text = std::fs::read_to_string(&file).unwrap();
        let dir = file.parent().unwrap();
        for link in relative_links(&text) {
            checked += 1;
            let (path, anchor) = link.split_once('#').unwrap_or((link.as_str(), ""));
            let target = if path.is_empty() {
                file.clone()
            } else {
                dir.join(path)
            };
            if !target.exists() {
                broken.push(format!("{}: {link} (no such file)", file.display()));
                continue;
            }
            if !anchor.is_empty() && target.extension().is_some_and(|x| x == "md") {
                let t = std::fs::read_to_string(&target).unwrap();
                let found = headings(&t).iter().any(|h| slug(h) == anchor);
                if !found {
                    broken.push(format!("{}: {link} (no such heading)", file.display()));
                }
            }
        }
    }
    assert!(
        checked > 50,
        "only {checked} links found: is the parser broken?"
    );
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_link_parser_sees_links_and_skips_code() {
    let t = "see [a](x.md#h) and ![img](p.png)\n`[no](skip.md)`\n```\n[no](fence.md)\n```\n[web](https://e.x)";
    assert_eq!(relative_links(t), vec!["x.md#h", "p.png"]);
    assert_eq!(
        slug(" Result 3: omnidirectional, Table II"),
        "result-3-omnidirectional-table-ii"
    );
    assert_eq!(
        headings("# A `b`\n```\n# not\n```\n## C"),
        vec![" A b", " C"]
    );
}
