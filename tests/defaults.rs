//! The picture a volume gets without tuning: the transfer function chosen from the data
//! (the modality where the file says it, else the histogram).

use std::path::{Path, PathBuf};
use std::process::Command;

use shearwarp::{default_for, Preset, Samples, Volume};

/// A 32³ i16 volume: `outside` noise around a ball of `inside` values (a ramp over its
/// radius, so the histogram has a spread).
fn ball(outside: (i16, i16), inside: (i16, i16)) -> Volume {
    let n = 32usize;
    let mut v = Vec::with_capacity(n * n * n);
    let mut x = 12345u32;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                let r = ((i as f64 - 15.5).powi(2)
                    + (j as f64 - 15.5).powi(2)
                    + (k as f64 - 15.5).powi(2))
                .sqrt();
                let s = if r < 12.0 {
                    let t = r / 12.0;
                    inside.0 as f64 + (inside.1 - inside.0) as f64 * (1.0 - t)
                } else {
                    outside.0 as f64 + (x % (outside.1 - outside.0 + 1) as u32) as f64
                };
                v.push(s as i16);
            }
        }
    }
    Volume::new([n, n, n], [1.0; 3], Samples::I16(v.into())).unwrap()
}

#[test]
fn an_i16_mri_gets_the_mr_ramp_over_its_tissue() {
    let v = ball((0, 12), (40, 120));
    let d = default_for(&v);
    assert_eq!(d.preset, Preset::Mr, "{}", d.why);
    // The ramp starts above the background noise and ends at the tissue's top, not at the
    // type's range or the noise.
    assert!(d.lo > 12.0 && d.lo < 40.0, "{d:?}");
    assert!(d.hi > 100.0 && d.hi <= 120.0, "{d:?}");
    assert!(d.why.contains("background"), "{}", d.why);
}

#[test]
fn ct_is_told_by_its_air_or_by_the_file() {
    let ct = ball((-1010, -990), (0, 1200));
    let d = default_for(&ct);
    assert_eq!(d.preset, Preset::CtBone, "{}", d.why);
    assert!(d.why.contains("air"), "{}", d.why);
    // Padding outside the scanner's field of view (-3024) does not hide the air.
    let Samples::I16(mut padded) = ct.samples().clone() else {
        unreachable!()
    };
    padded[..4000].fill(-3024);
    let padded = Volume::new(ct.dims(), [1.0; 3], Samples::I16(padded)).unwrap();
    assert_eq!(default_for(&padded).preset, Preset::CtBone);
    // A file that says MR is not taken for CT, whatever its values.
    let mut mr = ct.clone();
    mr.set_modality(Some("MR".into()));
    assert_eq!(default_for(&mr).preset, Preset::Mr);
    // A file that says CT is, without air.
    let mut no_air = ball((0, 12), (40, 1200));
    assert_eq!(default_for(&no_air).preset, Preset::Mr);
    no_air.set_modality(Some("CT".into()));
    let d = default_for(&no_air);
    assert_eq!(
        (d.preset, d.why.as_str()),
        (Preset::CtBone, "the file says CT")
    );
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("shearwarp-defaults-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_shearwarp"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn mean_luminance(path: &Path) -> f64 {
    let img = image::open(path).unwrap().to_luma8();
    img.pixels().map(|p| p[0] as f64).sum::<f64>() / (img.width() * img.height()) as f64
}

/// An i16 MRI whose values stay under CT bone's 150 renders visibly by default (the CT-bone
/// preset, the old default for every i16 volume, leaves it black); `info` says what it
/// chooses and why; `--write-scene` records the choice, and the scene renders the same image.
#[test]
fn an_i16_mri_renders_visibly_with_the_defaults_and_the_choice_is_recorded() {
    let d = tmpdir("mri");
    let v = ball((0, 12), (40, 120));
    let Samples::I16(s) = v.samples() else {
        unreachable!()
    };
    let raw: Vec<u8> = s.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(d.join("mri.raw"), raw).unwrap();
    let vol = ["mri.raw", "--dims", "32,32,32", "--type", "i16"];
    let render = |extra: &[&str], out: &str| {
        let o = run(
            &d,
            &[&["render"][..], &vol, &["--size", "64", "-o", out], extra].concat(),
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        d.join(out)
    };
    let default = mean_luminance(&render(&[], "default.png"));
    let bone = mean_luminance(&render(&["--preset", "ct-bone"], "bone.png"));
    assert!(bone < 0.5, "CT bone shows the MRI: {bone}");
    assert!(default > 10.0, "the default picture is dark: {default}");
    let o = run(&d, &[&["info"][..], &vol].concat());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("default   mr over") && out.contains("background"),
        "{out}"
    );
    // The written scene names the preset and its points, and renders the same picture.
    let o = run(
        &d,
        &[
            &["render"][..],
            &vol,
            &["--size", "64", "--write-scene", "s.toml"],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let toml = std::fs::read_to_string(d.join("s.toml")).unwrap();
    assert!(
        toml.contains("preset = \"mr\"") && toml.contains("opacity = ["),
        "{toml}"
    );
    let o = run(&d, &["render", "--scene", "s.toml", "-o", "again.png"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(d.join("again.png")).unwrap(),
        std::fs::read(d.join("default.png")).unwrap()
    );
}

/// The intensity modes get a grey window over the data's robust range, not a preset's
/// colours: MIP of a CT-like volume leaves the air black and the bone white; `--window`
/// sets the window (center, width) and is recorded in a written scene; a bad window is a
/// usage error.
#[test]
fn intensity_modes_get_a_grey_window_and_window_sets_it() {
    let d = tmpdir("window");
    let v = ball((-1010, -990), (0, 1200));
    let Samples::I16(s) = v.samples() else {
        unreachable!()
    };
    let raw: Vec<u8> = s.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(d.join("ct.raw"), raw).unwrap();
    let vol = [
        "ct.raw", "--dims", "32,32,32", "--type", "i16", "--mode", "mip", "--size", "64",
    ];
    let render = |extra: &[&str], out: &str| {
        let o = run(&d, &[&["render"][..], &vol, &["-o", out], extra].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        image::open(d.join(out)).unwrap().to_rgb8()
    };
    let img = render(&[], "mip.png");
    let corner = img.get_pixel(1, 1).0;
    let centre = img.get_pixel(32, 32).0;
    assert!(
        corner.iter().all(|&c| c < 8),
        "air is not black: {corner:?}"
    );
    assert!(
        centre.iter().all(|&c| c > 240),
        "the densest ray is not white: {centre:?}"
    );
    assert!(
        centre[0] == centre[1] && centre[1] == centre[2],
        "not grey: {centre:?}"
    );
    // A narrow window, 600 +- 100: the centre's maximum (1200) saturates, a ray whose
    // maximum is under 500 is black.
    let narrow = render(&["--window", "600,200"], "narrow.png");
    assert!(narrow.get_pixel(32, 32).0[0] == 255);
    assert!(narrow.get_pixel(1, 1).0[0] == 0);
    let o = run(
        &d,
        &[
            &["render"][..],
            &vol,
            &["--window", "600,200", "--write-scene", "w.toml"],
        ]
        .concat(),
    );
    assert!(o.status.success());
    let toml = std::fs::read_to_string(d.join("w.toml")).unwrap();
    assert!(toml.contains("window = [600.0, 200.0]"), "{toml}");
    let o = run(
        &d,
        &[
            &["render"][..],
            &vol,
            &["--window", "600,-5", "-o", "x.png"],
        ]
        .concat(),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("positive width"));
}
