//! Opening a generated page in headless Chromium, as a reader would.

use std::path::Path;
use std::process::Command;

/// Opens `page` in headless Chromium inside a frame of a test page that, once everything
/// has loaded, writes how many of the report's images decoded to a non-empty size;
/// asserts that all `images` did and that the page has at least `min_tables` tables.
pub fn check_in_chromium(page: &Path, images: usize, min_tables: usize) {
    let chromium = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|c| Command::new(c).arg("--version").output().is_ok_and(|o| o.status.success()))
        .expect("Chromium is needed for this test (Debian: apt-get install chromium; scripts/test.sh installs it)");
    let dir = page.parent().unwrap();
    let probe = dir.join("probe.html");
    std::fs::write(
        &probe,
        r#"<!DOCTYPE html><html><body><iframe id="f" src="report.html" width="1200" height="900"></iframe>
<pre id="out">pending</pre>
<script>
document.getElementById('f').addEventListener('load', () => {
  const d = document.getElementById('f').contentDocument;
  const imgs = Array.from(d.images);
  const ok = imgs.filter(i => i.complete && i.naturalWidth > 0 && i.naturalHeight > 0).length;
  const tables = d.querySelectorAll('table').length;
  document.getElementById('out').textContent = `images ${ok}/${imgs.length} tables ${tables} title ${d.title}`;
});
</script></body></html>"#,
    )
    .unwrap();
    let out = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--allow-file-access-from-files",
            "--virtual-time-budget=10000",
            "--dump-dom",
        ])
        .arg(format!("file://{}", probe.display()))
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    let line = dom
        .lines()
        .find(|l| l.contains("<pre id=\"out\">"))
        .unwrap_or_else(|| {
            panic!(
                "no result in Chromium's DOM: {dom}\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    eprintln!("chromium: {line}");
    assert!(
        line.contains(&format!("images {images}/{images}")),
        "{line}"
    );
    assert!(line.contains("tables "), "{line}");
    let tables: usize = line
        .split("tables ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    assert!(tables >= min_tables, "{line}");
}
