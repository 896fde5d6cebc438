//! `hoi report` and `hoi eval --html` in a real browser: headless Chromium
//! (Debian's `chromium`, which `.ci/run` installs) opens each page from disk,
//! runs its script, and the test reads back the rendered DOM, the console and
//! a screenshot. Without Chromium the test fails and says how to install it
//! (`HOI_SKIP_BROWSER=1` skips it on a machine that cannot have one).

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::path::Path;
use std::process::Command;

use support::{hoi, run_ok, synth_factory, synth_homecare, train_quietly};

/// Chromium's flags for a closed machine: no sandbox (root), no GPU, none of
/// its background connections, a fresh profile.
fn chromium(dir: &Path, args: &[&str], page: &Path) -> (String, String) {
    let profile = dir.join(format!(
        "profile-{}",
        page.file_stem().unwrap().to_string_lossy()
    ));
    let out = Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("chromium runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Opens `page`: its script ran (the table of contents lists every section),
/// every `expected` section rendered, the console holds no error, and a
/// screenshot is a real PNG.
fn check_in_browser(dir: &Path, page: &Path, expected: &[&str]) {
    let (dom, log) = chromium(dir, &["--dump-dom"], page);
    for id in expected {
        assert!(
            dom.contains(&format!("<section id=\"{id}\">")),
            "no {id} section"
        );
        assert!(
            dom.contains(&format!("<a href=\"#{id}\">")),
            "{id} is not in the contents: the script did not run"
        );
    }
    assert!(
        dom.contains(&format!("data-sections=\"{}\"", expected.len())),
        "the script counted another number of sections"
    );
    assert!(dom.contains("<svg"), "no chart");
    for line in log.lines() {
        assert!(
            !(line.contains("CONSOLE") || line.contains("Uncaught")),
            "console: {line}"
        );
    }
    let png = dir.join(format!(
        "{}.png",
        page.file_stem().unwrap().to_string_lossy()
    ));
    let arg = format!("--screenshot={}", png.display());
    chromium(
        dir,
        &["--hide-scrollbars", "--window-size=1000,1600", &arg],
        page,
    );
    let bytes = std::fs::read(&png).expect("a screenshot");
    assert!(
        bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
        "{} bytes",
        bytes.len()
    );
}

#[test]
fn run_and_eval_pages_render_in_headless_chromium() {
    if std::env::var_os("HOI_SKIP_BROWSER").is_some() {
        eprintln!("HOI_SKIP_BROWSER is set: the browser test is skipped");
        return;
    }
    assert!(
        Command::new("chromium").arg("--version").output().is_ok(),
        "this test opens the reports in headless Chromium: install it (apt-get install chromium), or set HOI_SKIP_BROWSER=1"
    );
    let dir = common::tempdir();
    // An ECC run with a validation split (curves, explained graphs) ...
    let data = dir.path().join("homecare.csv");
    synth_homecare(&data, 10, 3);
    let run = dir.path().join("ecc");
    train_quietly(
        "[data]\ntest_fraction = 0.25\nval_fraction = 0.2\n[ecc]\nembedding_dim = 8\nwidths = [8]\nfc = [8]\n[train]\nepochs = 4\nbatch_size = 32\nschedule = \"cosine\"\n",
        &data,
        &run,
    );
    run_ok(hoi().args(["report", "--run"]).arg(&run));
    let page = run.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: nothing to fetch (the SVG namespace is a name, not a fetch).
    for fetch in ["<link", "src=", "url(", "@import", "https://"] {
        assert!(!html.contains(fetch), "the page fetches something: {fetch}");
    }
    check_in_browser(
        dir.path(),
        &page,
        &[
            "config",
            "data",
            "curves",
            "confusion",
            "per-class",
            "coverage",
            "explained",
        ],
    );
    // ... `hoi eval --html` on fresh data ...
    let fresh = dir.path().join("fresh.csv");
    synth_homecare(&fresh, 5, 9);
    let out = dir.path().join("eval");
    run_ok(
        hoi()
            .args(["eval", "--html", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&fresh)
            .arg("--out")
            .arg(&out),
    );
    check_in_browser(
        dir.path(),
        &out.join("report.html"),
        &["confusion", "per-class", "coverage"],
    );
    // ... and a GCN-GRU run: accuracy by robot and by time since the start.
    let factory = dir.path().join("factory.csv");
    synth_factory(&factory, 12, 2);
    let gru = dir.path().join("gru");
    train_quietly(
        "model = \"gcn-gru\"\n[data]\nanchor = \"person\"\nmin_nodes = 1\nunknown_object = \"box\"\ntest_fraction = 0.25\nval_fraction = 0.25\n[sequence]\nhistory = 2\nstride = 3\nevery = 6\n[gcn]\nembedding_dim = 8\nwidths = [8]\n[temporal]\nhidden = 8\n[train]\nepochs = 2\n",
        &factory,
        &gru,
    );
    run_ok(hoi().args(["report", "--run"]).arg(&gru));
    let html = std::fs::read_to_string(gru.join("report.html")).unwrap();
    assert!(
        html.contains("<th>robot</th>") && html.contains(">r0<"),
        "accuracy by robot"
    );
    check_in_browser(
        dir.path(),
        &gru.join("report.html"),
        &[
            "config",
            "data",
            "curves",
            "confusion",
            "per-class",
            "coverage",
            "by-robot",
        ],
    );
}
