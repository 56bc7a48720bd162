//! Every image a document links to is committed (issue 27: 15 of the 20
//! were missing). `jobs/gallery.sh` makes them with the commands their
//! pages show.

const REPO: &str = env!("CARGO_MANIFEST_DIR");

/// `(document, link)` of every Markdown image `![alt](link)` in README.md,
/// docs/*.md and jobs/README.md (links to the web are left out).
fn image_links() -> Vec<(std::path::PathBuf, String)> {
    let root = std::path::Path::new(REPO);
    let mut docs = vec![root.join("README.md"), root.join("jobs/README.md")];
    let mut pages: Vec<_> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    pages.sort();
    docs.extend(pages);
    let mut out = Vec::new();
    for d in docs {
        let text = std::fs::read_to_string(&d).unwrap();
        let mut rest = text.as_str();
        while let Some(i) = rest.find("![") {
            rest = &rest[i + 2..];
            let Some(j) = rest.find("](") else { break };
            let after = &rest[j + 2..];
            let Some(k) = after.find(')') else { break };
            let link = after[..k].split_whitespace().next().unwrap_or("").to_string();
            if !link.starts_with("http://") && !link.starts_with("https://") {
                out.push((d.clone(), link));
            }
            rest = &after[k..];
        }
    }
    out
}

#[test]
fn every_linked_image_exists() {
    let links = image_links();
    assert!(links.len() >= 20, "found only {} image links: the extraction is broken", links.len());
    let missing: Vec<String> = links
        .iter()
        .filter(|(doc, link)| !doc.parent().unwrap().join(link).is_file())
        .map(|(doc, link)| format!("{} links to {link}", doc.strip_prefix(REPO).unwrap_or(doc).display()))
        .collect();
    assert!(
        missing.is_empty(),
        "{} linked image(s) missing (bash jobs/gallery.sh makes them):\n{}",
        missing.len(),
        missing.join("\n")
    );
    // Committed, not only present here (`*.png` is ignored elsewhere): in
    // a git checkout, every linked image is tracked.
    let root = std::path::Path::new(REPO);
    if root.join(".git").exists() {
        let untracked: Vec<String> = links
            .iter()
            .map(|(doc, link)| doc.parent().unwrap().join(link))
            .filter(|p| {
                let rel = p.strip_prefix(root).unwrap_or(p);
                !std::process::Command::new("git")
                    .args(["ls-files", "--error-unmatch"])
                    .arg(rel)
                    .current_dir(root)
                    .stdout(std::process::Stdio::null())
                    .stderr(std::process::Stdio::null())
                    .status()
                    .is_ok_and(|s| s.success())
            })
            .map(|p| p.display().to_string())
            .collect();
        assert!(untracked.is_empty(), "linked image(s) not committed (git add -f):\n{}", untracked.join("\n"));
    }
    // And the gallery script makes every docs/images picture but the
    // scaling plots (brickcast scaling report's).
    let script = std::fs::read_to_string(std::path::Path::new(REPO).join("jobs/gallery.sh")).unwrap();
    for (_, link) in &links {
        let name = link.rsplit('/').next().unwrap();
        if link.contains("images/") && !name.starts_with("scaling-") && name != "demo.png" && name != "enzo_dd0018.png"
        {
            assert!(script.contains(name), "jobs/gallery.sh does not make {name}");
        }
    }
}
