//! `shearwarp view` end to end under an X server: Xvfb started for the test, the window
//! driven by xdotool (drag, resize, `s`, `p`, `q`); the saved PNG must equal, byte for byte,
//! what the printed `shearwarp render` command writes. Where Xvfb or xdotool is missing the
//! test says so and passes, unless `SHEARWARP_REQUIRE_WINDOW_TEST` is set (as `.ci/run`
//! sets it, after installing both).

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_shearwarp");

fn have(cmd: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {cmd}")])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// An Xvfb server on a display number of its own, stopped on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Xvfb {
    /// Xvfb picks a free display itself (`-displayfd`: it writes the number to its stdout
    /// once it accepts connections), so lock files that a killed server left in /tmp (Xvfb
    /// removes a lock whose process is gone) never use up the display numbers.
    fn start() -> Xvfb {
        let mut child = Command::new("Xvfb")
            .args([
                "-displayfd",
                "1",
                "-screen",
                "0",
                "800x600x24",
                "-nolisten",
                "tcp",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("Xvfb starts");
        let number = lines_of(&mut child).recv_timeout(Duration::from_secs(20));
        match number {
            Ok(n) if n.trim().parse::<u32>().is_ok() => Xvfb {
                child,
                display: format!(":{}", n.trim()),
            },
            other => {
                let _ = child.kill();
                let status = child.wait();
                panic!("Xvfb printed no display number ({other:?}, {status:?})");
            }
        }
    }
}

impl Drop for Xvfb {
    /// SIGTERM, so that the server removes its lock file and socket (SIGKILL leaves both).
    fn drop(&mut self) {
        let term = Command::new("kill")
            .arg(self.child.id().to_string())
            .status();
        if !term.is_ok_and(|s| s.success()) {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

fn xdotool(display: &str, args: &[&str]) -> String {
    let out = Command::new("xdotool")
        .args(args)
        .env("DISPLAY", display)
        .output()
        .expect("xdotool runs");
    assert!(
        out.status.success(),
        "xdotool {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// The lines `child` prints, as they come.
fn lines_of(child: &mut Child) -> Receiver<String> {
    let (tx, lines) = channel();
    let out = child.stdout.take().expect("stdout piped");
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(|l| l.ok()) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    lines
}

/// Whether the tools a test needs are installed; where they are not, the test is skipped,
/// unless `SHEARWARP_REQUIRE_WINDOW_TEST` is set.
fn tools(names: &[&str]) -> bool {
    if names.iter().all(|n| have(n)) {
        return true;
    }
    assert!(
        std::env::var_os("SHEARWARP_REQUIRE_WINDOW_TEST").is_none(),
        "{names:?} are needed for the window tests"
    );
    eprintln!("skipped: one of {names:?} is not installed");
    false
}

/// The next line of the viewer's output that satisfies `want`, within 30 s.
fn wait_for(lines: &Receiver<String>, what: &str, want: impl Fn(&str) -> bool) -> String {
    let end = Instant::now() + Duration::from_secs(30);
    loop {
        let left = end.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(l) if want(&l) => return l,
            Ok(_) => {}
            Err(_) => panic!("the viewer never printed {what}"),
        }
    }
}

#[test]
fn the_viewer_saves_what_its_printed_command_renders() {
    if !tools(&["Xvfb", "xdotool"]) {
        return;
    }
    let x = Xvfb::start();
    let dir = std::env::temp_dir().join(format!("shearwarp-window-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut viewer = Command::new(BIN)
        .args(["view", "--size", "200,160", "--stats", "--save-dir"])
        .arg(&dir)
        .current_dir(&dir)
        .env("DISPLAY", &x.display)
        .env_remove("WAYLAND_DISPLAY")
        .stdout(Stdio::piped())
        .spawn()
        .expect("the viewer starts");
    let lines = lines_of(&mut viewer);
    let rest = |size: &'static str| {
        move |l: &str| l.starts_with("frame ") && l.ends_with(&format!("size {size} rest"))
    };
    let first = wait_for(&lines, "a first refined frame", rest("200x160"));
    assert!(first.contains("composite ss2-z2"), "{first}");
    let w = xdotool(
        &x.display,
        &["search", "--sync", "--name", "shearwarp view"],
    );
    let w = w.lines().next().unwrap().to_string();

    // A drag: classic frames while it moves, a refined one once it is let go.
    let mut drag = vec!["mousemove", "--window", &w, "100", "80", "mousedown", "1"];
    let pts: Vec<String> = (1..=12)
        .flat_map(|i| [(100 + 4 * i).to_string(), (80 + 2 * i).to_string()])
        .collect();
    for p in pts.chunks(2) {
        drag.extend(["mousemove", "--window", &w, &p[0], &p[1], "sleep", "0.02"]);
    }
    drag.extend(["mouseup", "1"]);
    xdotool(&x.display, &drag);
    wait_for(&lines, "a frame while dragging", |l| {
        l.starts_with("frame composite ss1-z1") && l.ends_with(" moving")
    });
    wait_for(&lines, "a refined frame after the drag", rest("200x160"));

    // The wheel zooms, shift + drag pans, ctrl + drag moves the transfer function: each
    // ends in a refined frame (and the saved image below must still be the printed one).
    xdotool(&x.display, &["windowfocus", "--sync", &w]);
    xdotool(
        &x.display,
        &[
            "mousemove",
            "--window",
            &w,
            "100",
            "80",
            "click",
            "4",
            "click",
            "4",
        ],
    );
    wait_for(&lines, "a refined frame after the wheel", rest("200x160"));
    for hold in ["shift", "ctrl"] {
        xdotool(
            &x.display,
            &[
                "keydown",
                hold,
                "mousemove",
                "--window",
                &w,
                "60",
                "60",
                "mousedown",
                "1",
                "mousemove",
                "--window",
                &w,
                "90",
                "70",
                "sleep",
                "0.05",
                "mousemove",
                "--window",
                &w,
                "110",
                "50",
                "mouseup",
                "1",
                "keyup",
                hold,
            ],
        );
        wait_for(&lines, "a refined frame after the drag", rest("200x160"));
    }

    // A resize resizes the image.
    xdotool(&x.display, &["windowsize", &w, "240", "180"]);
    wait_for(&lines, "a frame at the new size", rest("240x180"));

    // Keys go to the focused window (no window manager gives it focus under Xvfb).
    xdotool(&x.display, &["windowfocus", "--sync", &w]);
    xdotool(&x.display, &["key", "s"]);
    let saved = wait_for(&lines, "saved", |l| l.starts_with("saved "));
    let saved = PathBuf::from(saved.trim_start_matches("saved "));
    xdotool(&x.display, &["key", "p"]);
    let cmd = wait_for(&lines, "the command", |l| {
        l.starts_with("shearwarp render ")
    });
    for part in [
        "--size 240,180",
        "--rotate x:",
        "--zoom 1.",
        "--pan ",
        "--opacity ",
    ] {
        assert!(cmd.contains(part), "{part}: {cmd}");
    }
    xdotool(&x.display, &["key", "q"]);
    let t = Instant::now();
    let status = loop {
        if let Some(s) = viewer.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "the viewer did not quit"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status}");

    // The printed command, run by a shell, writes the same bytes as `s` saved.
    let printed = dir.join("printed.png");
    let line = format!(
        "{} -o {}",
        cmd.replacen("shearwarp", BIN, 1),
        printed.display()
    );
    let st = Command::new("sh")
        .args(["-c", &line])
        .current_dir(&dir)
        .status()
        .unwrap();
    assert!(st.success(), "{line}");
    let a = std::fs::read(&saved).unwrap();
    let b = std::fs::read(&printed).unwrap();
    assert!(
        a == b,
        "{} and {} differ",
        saved.display(),
        printed.display()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn no_display_is_a_clear_error() {
    let out = Command::new(BIN)
        .args(["view", "--size", "64"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("WAYLAND_SOCKET")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no display") && err.contains("DISPLAY"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_view_options_are_refused_before_any_window() {
    for (args, says) in [
        (&["view", "--frames", "3"][..], "--frames"),
        (
            &["view", "--save-dir", "/nonexistent/shearwarp"][..],
            "--save-dir",
        ),
        (&["view", "--max-memory", "lots"][..], "--max-memory"),
        (&["view", "--size", "0"][..], "size"),
        (&["view", "--mode", "sideways"][..], "sideways"),
        (&["view", "--sample-normals"][..], "--preintegrated"),
        (&["view", "--perspective", "30"][..], "--perspective"),
    ] {
        let out = Command::new(BIN)
            .args(args)
            .env_remove("DISPLAY")
            .env_remove("WAYLAND_DISPLAY")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(says) && !err.contains("no display"),
            "{args:?}: {err}"
        );
    }
}

/// Under Weston's headless backend (Wayland), where it is installed: the window opens and a
/// refined frame reaches the screen. (Weston's headless backend takes no input from a test
/// driver, so the drags and keys are the X11 test's.)
#[test]
fn the_viewer_opens_on_wayland() {
    if !tools(&["weston"]) {
        return;
    }
    let dir = std::env::temp_dir().join(format!("shearwarp-wayland-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut perms = std::fs::metadata(&dir).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o700);
    std::fs::set_permissions(&dir, perms).unwrap();
    let mut weston = Command::new("weston")
        .args([
            "--backend=headless-backend.so",
            "--socket=shearwarp-test",
            "--width=400",
            "--height=300",
        ])
        .env("XDG_RUNTIME_DIR", &dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("weston starts");
    let sock = dir.join("shearwarp-test");
    let t = Instant::now();
    while !sock.exists() && t.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut viewer = Command::new(BIN)
        .args(["view", "--size", "120,100", "--stats"])
        .current_dir(&dir)
        .env("XDG_RUNTIME_DIR", &dir)
        .env("WAYLAND_DISPLAY", "shearwarp-test")
        .env_remove("DISPLAY")
        .stdout(Stdio::piped())
        .spawn()
        .expect("the viewer starts");
    let lines = lines_of(&mut viewer);
    let shown = std::panic::catch_unwind(|| {
        wait_for(&lines, "a refined frame", |l| {
            l.starts_with("frame ") && l.ends_with("size 120x100 rest")
        })
    });
    let _ = viewer.kill();
    let _ = viewer.wait();
    let _ = weston.kill();
    let _ = weston.wait();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(shown.is_ok(), "no frame reached the Wayland window");
}
