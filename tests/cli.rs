//! The command line: the demo, each input format, outputs, and exit codes for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_shearwarp"))
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("shearwarp-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(dir: &Path, args: &[&str]) -> Output {
    bin().current_dir(dir).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn render_without_a_volume_writes_the_demo() {
    let d = tmpdir("demo");
    let o = run(&d, &["render"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(d.join("render.png")).unwrap().to_rgba8();
    assert_eq!(img.dimensions(), (256, 256));
    // The head covers a good part of the image and the corners are background.
    let lit = img.pixels().filter(|p| p[0] > 40).count();
    assert!(lit > 256 * 256 / 10, "only {lit} lit pixels");
    assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0, 255]);
}

#[test]
fn renders_raw_nrrd_and_den_inputs_to_png_and_exr() {
    let d = tmpdir("formats");
    let o = run(
        &d,
        &[
            "phantom",
            "sphere",
            "--size",
            "24",
            "-o",
            "s.nrrd",
            "--compress",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(
        &d,
        &["phantom", "marschner-lobb", "--size", "20", "-o", "ml.raw"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(
        &d,
        &["phantom", "shepp-logan", "--size", "20", "-o", "sl.den"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(
        &d,
        &[
            "render", "s.nrrd", "--size", "40,30", "-o", "s.png", "--bits", "16",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(d.join("s.png")).unwrap();
    assert_eq!((img.width(), img.height()), (40, 30));
    assert!(matches!(img, image::DynamicImage::ImageRgba16(_)));
    let o = run(
        &d,
        &[
            "render", "ml.raw", "--dims", "20,20,20", "--type", "u8", "--rotate", "x:-30", "-o",
            "ml.exr", "--mode", "mip",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let exr = exr::prelude::read_first_rgba_layer_from_file(
        d.join("ml.exr"),
        |res, _| vec![[0f32; 4]; res.width() * res.height()],
        |buf, p, (r, g, b, a): (f32, f32, f32, f32)| buf[p.y() * 256 + p.x()] = [r, g, b, a],
    )
    .unwrap();
    assert!(exr
        .layer_data
        .channel_data
        .pixels
        .iter()
        .any(|p| p[0] > 0.1));
    let o = run(
        &d,
        &[
            "render",
            "sl.den",
            "--frames",
            "3",
            "--step-deg",
            "10",
            "-o",
            "t.png",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for i in 0..3 {
        assert!(d.join(format!("t_{i:04}.png")).exists());
    }
    let o = run(&d, &["info", "s.nrrd"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("24 x 24 x 24") && out.contains("u8"), "{out}");
}

#[test]
fn timing_prints_one_line_of_medians() {
    let d = tmpdir("timing");
    let o = run(&d, &["render", "--frames", "4", "--timing", "--size", "64"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let line = out.lines().find(|l| l.starts_with("ms_per_frame")).unwrap();
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!((f[1], f[3], f[5]), ("median", "min", "max"));
    let (med, min, max): (f64, f64, f64) = (
        f[2].parse().unwrap(),
        f[4].parse().unwrap(),
        f[6].parse().unwrap(),
    );
    assert!(min <= med && med <= max);
    let pre = out
        .lines()
        .find(|l| l.starts_with("preprocess_ms"))
        .unwrap();
    assert!(
        pre.contains("classify") && pre.contains("rle") && pre.contains("peak_rss_bytes"),
        "{pre}"
    );
}

#[test]
fn nonsense_options_exit_2_and_write_nothing() {
    let d = tmpdir("usage");
    let cases: &[&[&str]] = &[
        &["render", "--size", "0"],
        &["render", "--size", "10,x"],
        &["render", "--zoom", "-1"],
        &["render", "--zoom", "nan"],
        &["render", "--rotate", "y:nan"],
        &["render", "--rotate", "w:10"],
        &["render", "--max-opacity", "1.5"],
        &["render", "--supersample", "0"],
        &["render", "--supersample", "9"],
        &["compare", "--supersample", "99"],
        &["compare", "--methods", "sw-ss9"],
        &["compare", "--methods", "sw,teapot"],
        &["compare", "--reference", "bogus"],
        &["render", "--preintegrated", "--interp", "nearest"],
        &["render", "--preintegrated", "--mode", "mip"],
        &["render", "--sample-normals"],
        &[
            "render",
            "--sample-normals",
            "--preintegrated",
            "--mode",
            "mip",
        ],
        &["render", "--sample-normals", "--preintegrated", "--shadows"],
        &["render", "--shadows", "--no-shading"],
        &["render", "--shadows", "--light", "1,0,0.5"],
        &["render", "--shadow-bias", "0"],
        &["render", "--shadow-light", "3"],
        &["render", "--shadows", "--light", "0.8,-0.4,1"],
        &["render", "--mode", "sideways"],
        &["render", "--perspective", "0"],
        &["render", "--perspective", "170"],
        &["render", "--perspective", "150"],
        &["render", "--perspective", "30", "--slice-samples", "2"],
        &["render", "--perspective", "30", "--mode", "mip"],
        &["render", "--bits", "12"],
        &["render", "--frames", "0"],
        &["render", "--background", "2,0,0"],
        &["render", "--opacity", "0:0,10:3"],
        &["render", "-o", "out.jpg"],
        &["render", "--bogus"],
        &["phantom", "teapot", "-o", "x.nrrd"],
    ];
    for args in cases {
        let o = run(&d, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(!stderr(&o).is_empty());
        assert!(!stderr(&o).contains("panicked"), "{args:?}");
    }
    assert!(files(&d).is_empty(), "left behind: {:?}", files(&d));
}

#[test]
fn bad_data_exits_1_and_writes_nothing() {
    let d = tmpdir("data");
    std::fs::write(d.join("short.raw"), vec![0u8; 999]).unwrap();
    std::fs::write(
        d.join("bad.nrrd"),
        b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 9 9 9\nencoding: raw\n\nabc",
    )
    .unwrap();
    let o = run(
        &d,
        &[
            "render",
            "short.raw",
            "--dims",
            "10,10,10",
            "--type",
            "u8",
            "-o",
            "a.png",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("1 bytes too short"), "{}", stderr(&o));
    let o = run(&d, &["render", "bad.nrrd", "-o", "b.png"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("truncated"), "{}", stderr(&o));
    let o = run(&d, &["render", "missing.nrrd", "-o", "c.png"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("missing.nrrd"));
    assert_eq!(files(&d), vec!["bad.nrrd", "short.raw"]);
}

#[test]
fn output_path_equal_to_input_is_refused() {
    let d = tmpdir("same");
    std::fs::write(d.join("v.png"), vec![0u8; 8]).unwrap();
    let o = run(
        &d,
        &[
            "render", "v.png", "--dims", "2,2,2", "--type", "u8", "-o", "v.png",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(std::fs::read(d.join("v.png")).unwrap(), vec![0u8; 8]);
}

#[test]
fn every_subcommand_has_help() {
    for sub in ["render", "info", "phantom", "diff", "compare"] {
        let o = bin().args([sub, "--help"]).output().unwrap();
        assert!(o.status.success());
        assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"));
    }
    // compare runs its own methods on its own views: the flags that choose those for a
    // render are not offered.
    let help = |sub: &str| {
        String::from_utf8_lossy(&bin().args([sub, "--help"]).output().unwrap().stdout).into_owned()
    };
    let (render, compare) = (help("render"), help("compare"));
    for flag in [
        "--frames",
        "--step-deg",
        "--interp",
        "--supersample",
        "--slice-samples",
        "--grey",
    ] {
        assert!(render.contains(flag), "render --help lacks {flag}");
        assert!(!compare.contains(flag), "compare --help offers {flag}");
    }
    assert!(compare.contains("--rotate") && compare.contains("--csv"));
}

#[test]
fn scene_files_drive_render_and_flags_override_them() {
    let d = tmpdir("scene");
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("data");
    let scene = data.join("volpack-example.toml");
    let s = scene.to_str().unwrap();
    // The shipped scene renders the shipped volume: the same image as the built-in demo.
    let o = run(&d, &["render", "--scene", s, "-o", "a.png"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&d, &["render", "-o", "b.png"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(d.join("a.png")).unwrap(),
        std::fs::read(d.join("b.png")).unwrap()
    );
    // --volume replaces the scene's volume (a raw copy of it, read with --dims/--type), and
    // --size overrides the scene's size.
    let raw = d.join("brain.raw");
    std::fs::write(&raw, &shearwarp::DEMO_DEN[62..]).unwrap();
    let o = run(
        &d,
        &[
            "render",
            "--scene",
            s,
            "--volume",
            "brain.raw",
            "--dims",
            "128,128,84",
            "--type",
            "u8",
            "-o",
            "c.png",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(d.join("a.png")).unwrap(),
        std::fs::read(d.join("c.png")).unwrap()
    );
    let o = run(
        &d,
        &["render", "--scene", s, "--size", "100,60", "-o", "e.png"],
    );
    assert!(o.status.success());
    assert_eq!(image::open(d.join("e.png")).unwrap().width(), 100);
    // The resolved scene can be written out and read back.
    let o = run(
        &d,
        &[
            "render",
            "--scene",
            s,
            "--no-depth-cue",
            "--write-scene",
            "w.toml",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let w = shearwarp::Scene::load(&d.join("w.toml")).unwrap();
    assert!(w.depth_cue.is_none() && !w.lights.is_empty());
    // diff: identical images have RMSE 0, and the side-by-side image is three wide.
    let o = run(&d, &["diff", "a.png", "c.png", "--side-by-side", "sbs.png"]);
    assert!(
        String::from_utf8_lossy(&o.stdout).starts_with("rmse 0.000"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert_eq!(image::open(d.join("sbs.png")).unwrap().width(), 3 * 256);
    let o = run(&d, &["diff", "a.png", "e.png"]);
    assert_eq!(o.status.code(), Some(2));
    // A scene with an unknown field is a data error naming the file.
    std::fs::write(d.join("bad.toml"), "[view]\nspin = 3\n").unwrap();
    let o = run(&d, &["render", "--scene", "bad.toml"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("bad.toml") && stderr(&o).contains("spin"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_closed_stdout_stops_the_program_quietly_without_a_panic() {
    use std::process::Stdio;
    let d = tmpdir("pipe");
    // The timings are printed after the frames are rendered, by which time the reading end of
    // the pipe is gone.
    let mut child = bin()
        .current_dir(&d)
        .args(["render", "--frames", "8", "--timing", "--no-write"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{err}");
    assert!(o.status.success(), "{err}");
}

#[test]
fn no_write_renders_writes_nothing_and_says_so() {
    let d = tmpdir("nowrite");
    let o = run(&d, &["render", "--frames", "2", "--no-write"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(files(&d).is_empty(), "left behind: {:?}", files(&d));
    assert!(stderr(&o).contains("wrote nothing"), "{}", stderr(&o));
    assert!(!stderr(&o).contains("wrote render"), "{}", stderr(&o));
}

/// An 8-bit PNG frame, grey or RGBA, holds the library's float frame converted
/// ([`shearwarp::Image::convert`]): the CLI renders it straight into 8-bit pixels.
#[test]
fn eight_bit_pngs_hold_the_float_frame_converted() {
    let d = tmpdir("png8");
    let mut sc = shearwarp::Scene::demo();
    let render_lib = |sc: &shearwarp::Scene| {
        let vol = sc.load_volume().unwrap();
        let st = vol.stats(1);
        let tf = sc
            .transfer_function(vol.sample_type(), st.min, st.max)
            .unwrap();
        let r = shearwarp::Renderer::new(&vol, &tf, sc.classify_options().unwrap()).unwrap();
        r.render(&sc.view().unwrap(), &sc.settings().unwrap())
            .unwrap()
    };
    let o = run(&d, &["render", "--rotate", "y:33", "-o", "g.png"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // --rotate replaces the scene's rotations.
    sc.view.rotate = vec!["y:33".into()];
    let f = render_lib(&sc);
    let grey = image::open(d.join("g.png")).unwrap();
    assert!(matches!(grey, image::DynamicImage::ImageLuma8(_)));
    let same = |a: &[u8], b: &[u8]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x == y);
    assert!(same(&grey.into_luma8().into_raw(), &f.convert::<u8>().data));
    sc.render.grey = false;
    std::fs::write(d.join("c.toml"), sc.to_toml()).unwrap();
    let o = run(&d, &["render", "--scene", "c.toml", "-o", "c.png"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c = image::open(d.join("c.png")).unwrap();
    assert!(matches!(c, image::DynamicImage::ImageRgba8(_)));
    let want: Vec<u8> = f.convert::<[u8; 4]>().data.into_iter().flatten().collect();
    assert!(same(&c.into_rgba8().into_raw(), &want));
}

#[test]
fn library_errors_get_the_flag_that_changes_them() {
    let d = tmpdir("hints");
    // Neither a known name nor a known signature.
    std::fs::write(d.join("mystery.dat"), b"hello").unwrap();
    // A float volume with a NaN, given as raw.
    let mut f = Vec::new();
    for i in 0..8 {
        f.extend_from_slice(&(if i == 3 { f32::NAN } else { i as f32 }).to_le_bytes());
    }
    std::fs::write(d.join("nan.raw"), &f).unwrap();
    let raw = ["--dims", "2,2,2", "--type", "f32"];
    let cases: [(Vec<&str>, &str, i32); 3] = [
        (vec!["render", "mystery.dat"], "--dims X,Y,Z and --type", 1),
        (
            [&["render", "nan.raw"][..], &raw[..]].concat(),
            "--nan transparent|zero",
            1,
        ),
        (
            vec!["render", "--size", "4000", "--max-memory", "1"],
            "--max-memory",
            1,
        ),
    ];
    for (args, hint, code) in cases {
        let o = run(&d, &args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {e}");
        assert!(e.contains(hint), "{args:?}: {e}");
    }
    assert_eq!(files(&d), ["mystery.dat", "nan.raw"], "nothing written");
}

#[test]
fn a_bad_scene_value_is_reported_like_a_bad_key() {
    let d = tmpdir("scene-values");
    let cases = [
        (
            "key.toml",
            "[render]\nmoda = \"composite\"\n",
            "line 2, column 1",
        ),
        (
            "mode.toml",
            "[render]\nmode = \"compsite\"\n",
            "line 2, column 8",
        ),
        (
            "interp.toml",
            "\n[render]\ninterp = \"cubic\"\n",
            "line 3, column 10",
        ),
        (
            "type.toml",
            "[volume]\ntype = \"u12\"\n",
            "line 2, column 8",
        ),
        (
            "endian.toml",
            "[volume]\nendian = \"middle\"\n",
            "line 2, column 10",
        ),
        (
            "nan.toml",
            "[volume]\nnan = \"maybe\"\n",
            "line 2, column 7",
        ),
        (
            "preset.toml",
            "[transfer]\npreset = \"ct-lung\"\n",
            "line 2, column 10",
        ),
        (
            "crop.toml",
            "[render]\ncrop = \"1:2,3\"\n",
            "line 2, column 8",
        ),
        (
            "clip.toml",
            "[render]\nclip = [[0, 0, 0, 1]]\n",
            "line 2, column 8",
        ),
    ];
    for (name, text, at) in cases {
        std::fs::write(d.join(name), text).unwrap();
        let o = run(&d, &["render", "--scene", name, "-o", "out.png"]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {e}");
        assert!(e.contains(name) && e.contains(at), "{name}: {e}");
    }
    assert!(!d.join("out.png").exists());
}

#[test]
fn nifti_and_vti_files_render_as_their_samples_given_raw() {
    let d = tmpdir("nifti");
    // The same i16 samples (CT-like) as .nii.gz, as zlib-compressed .vti, and raw.
    for (out, extra) in [
        ("sl.nii.gz", None),
        ("sl.vti", Some("--compress")),
        ("sl.raw", None),
    ] {
        let mut args = vec![
            "phantom",
            "shepp-logan",
            "--size",
            "24",
            "--type",
            "i16",
            "-o",
            out,
        ];
        args.extend(extra);
        let o = run(&d, &args);
        assert!(o.status.success(), "{out}: {}", stderr(&o));
    }
    let common = [
        "--rotate", "y:30", "--rotate", "x:-20", "--size", "64", "--preset", "grey",
    ];
    let raw = ["--dims", "24,24,24", "--type", "i16", "--spacing", "1,1,1"];
    let render = |file: &str, extra: &[&str]| -> Vec<u8> {
        let args = [&["render", file, "-o", "out.png"][..], extra, &common].concat();
        let o = run(&d, &args);
        assert!(o.status.success(), "{file}: {}", stderr(&o));
        std::fs::read(d.join("out.png")).unwrap()
    };
    let reference = render("sl.raw", &raw);
    assert!(
        render("sl.nii.gz", &[]) == reference,
        "the NIfTI render differs from the raw one"
    );
    assert!(
        render("sl.vti", &[]) == reference,
        "the .vti render differs from the raw one"
    );
    let img = image::load_from_memory(&reference).unwrap().to_luma8();
    assert!(img.pixels().any(|p| p[0] > 30), "an empty picture");
    for (file, format) in [("sl.nii.gz", "Nifti"), ("sl.vti", "Vti")] {
        let o = run(&d, &["info", file]);
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{file}: {}", stderr(&o));
        assert!(out.contains("24 x 24 x 24") && out.contains("i16"), "{out}");
        assert!(out.contains(&format!("format    {format}")), "{out}");
    }
}

#[test]
fn the_named_side_faces_the_viewer() {
    // A 16³ volume stored as RAS: value 200 in the anterior slab (y ≥ 12), 100 in the
    // posterior one (y < 4), and between them 150 in the superior one (z ≥ 12) and 250 in
    // the inferior one (z < 4); red, green, blue and yellow.
    let d = tmpdir("views");
    let mut v = vec![0u8; 16 * 16 * 16];
    for z in 0..16 {
        for y in 0..16 {
            for x in 4..12 {
                let i = x + 16 * (y + 16 * z);
                if y >= 12 {
                    v[i] = 200;
                } else if y < 4 {
                    v[i] = 100;
                } else if z >= 12 {
                    v[i] = 150;
                } else if z < 4 {
                    v[i] = 250;
                }
            }
        }
    }
    std::fs::write(d.join("v.raw"), &v).unwrap();
    let tf = [
        "--opacity",
        "0:0,90:0,91:1,255:1",
        "--color",
        "100:0:1:0,150:0:0:1,200:1:0:0,250:1:1:0,255:1:1:0",
        "--no-shading",
        "--size",
        "32",
    ];
    let raw = ["v.raw", "--dims", "16,16,16", "--type", "u8"];
    let mean = |side: &str| -> [f64; 3] {
        let out = format!("{side}.png");
        let args = [&["render"][..], &raw, &tf, &["--view", side, "-o", &out]].concat();
        let o = run(&d, &args);
        assert!(o.status.success(), "{side}: {}", stderr(&o));
        let img = image::open(d.join(&out)).unwrap().to_rgb8();
        let mut s = [0.0; 3];
        for p in img.pixels() {
            for c in 0..3 {
                s[c] += p[c] as f64;
            }
        }
        s.map(|x| x / img.len() as f64 * 3.0)
    };
    let front = mean("anterior");
    assert!(
        front[0] > 4.0 * front[1].max(front[2]),
        "anterior: red in front, {front:?}"
    );
    let back = mean("posterior");
    assert!(
        back[1] > 4.0 * back[0].max(back[2]),
        "posterior: green in front, {back:?}"
    );
    let top = mean("superior");
    // From above, the superior slab's blue between the red and green slabs' tops.
    assert!(
        top[2] > 1.5 * top[0].max(top[1]),
        "superior: blue on top, {top:?}"
    );
    let bottom = mean("inferior");
    assert!(bottom[2] < 0.1 * top[2], "inferior: no blue, {bottom:?}");
    let o = run(&d, &[&["render"][..], &raw, &["--view", "front"]].concat());
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("anterior, posterior"), "{}", stderr(&o));
}

#[test]
fn a_tiff_stack_and_a_folder_of_slices_render_as_their_samples_given_raw() {
    use tiff::encoder::{colortype::Gray16, TiffEncoder};
    let d = tmpdir("tiff");
    // 20 slices of 24 x 16 u16 samples: a ball of bright voxels in a dim box.
    let (w, h, n) = (24u32, 16u32, 20usize);
    let value = |x: u32, y: u32, z: usize| -> u16 {
        let (dx, dy, dz) = (x as f64 - 12.0, y as f64 - 8.0, z as f64 - 10.0);
        if dx * dx + dy * dy + dz * dz < 36.0 {
            4000
        } else {
            300
        }
    };
    let pages: Vec<Vec<u16>> = (0..n)
        .map(|z| {
            (0..h)
                .flat_map(|y| (0..w).map(move |x| value(x, y, z)))
                .collect()
        })
        .collect();
    let mut f = std::io::Cursor::new(Vec::new());
    let mut enc = TiffEncoder::new(&mut f).unwrap();
    for p in &pages {
        enc.write_image::<Gray16>(w, h, p).unwrap();
    }
    std::fs::write(d.join("stack.tif"), f.into_inner()).unwrap();
    std::fs::create_dir_all(d.join("slices")).unwrap();
    for (k, p) in pages.iter().enumerate() {
        let mut f = std::io::Cursor::new(Vec::new());
        TiffEncoder::new(&mut f)
            .unwrap()
            .write_image::<Gray16>(w, h, p)
            .unwrap();
        std::fs::write(d.join(format!("slices/z{k}.tif")), f.into_inner()).unwrap();
    }
    let raw: Vec<u8> = pages
        .concat()
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(d.join("stack.raw"), raw).unwrap();
    let common = ["--rotate", "y:40", "--rotate", "x:-25", "--size", "48"];
    let render = |args: &[&str]| -> Vec<u8> {
        let o = run(
            &d,
            &[&["render"][..], args, &common, &["-o", "out.png"]].concat(),
        );
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        std::fs::read(d.join("out.png")).unwrap()
    };
    let reference = render(&["stack.raw", "--dims", "24,16,20", "--type", "u16"]);
    assert!(
        render(&["stack.tif"]) == reference,
        "the TIFF render differs from the raw one"
    );
    assert!(
        render(&["slices"]) == reference,
        "the folder's render differs from the raw one"
    );
    let img = image::load_from_memory(&reference).unwrap().to_luma8();
    assert!(img.pixels().any(|p| p[0] > 30), "an empty picture");
}

/// Lists of values may start with a minus sign (CT values in HU): `--opacity -500:0,300:1`
/// is the same as `--opacity=-500:0,300:1`, and a negative where none is allowed gets the
/// option's own error, not advice about `--`.
#[test]
fn negative_numbers_are_values_in_every_list_option() {
    let d = tmpdir("negative");
    let o = run(
        &d,
        &[
            "phantom",
            "shepp-logan",
            "--size",
            "24",
            "--type",
            "i16",
            "-o",
            "sl.nrrd",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let render = |args: &[&str], out: &str| {
        let o = run(
            &d,
            &[&["render", "sl.nrrd", "--size", "32", "-o", out][..], args].concat(),
        );
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        std::fs::read(d.join(out)).unwrap()
    };
    let spaced = render(
        &[
            "--opacity",
            "-500:0,300:1",
            "--color",
            "-500:1:1:1,300:1:0.5:0.2",
            "--gradient-opacity",
            "0:1,1:1",
            "--min-opacity",
            "-0",
            "--depth-cue",
            "1,-0",
            "--material",
            "0.2,0.8,0,10",
        ],
        "a.png",
    );
    let joined = render(
        &[
            "--opacity=-500:0,300:1",
            "--color=-500:1:1:1,300:1:0.5:0.2",
            "--gradient-opacity=0:1,1:1",
            "--min-opacity=-0",
            "--depth-cue=1,-0",
            "--material=0.2,0.8,0,10",
        ],
        "b.png",
    );
    assert!(spaced == joined, "the two spellings render differently");
    let o = run(
        &d,
        &["render", "sl.nrrd", "--spacing", "-1,1,1", "-o", "c.png"],
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        !e.contains("-- -") && e.contains("spacing must be positive"),
        "{e}"
    );
}

/// An output in a missing directory is named as such before any work, and a rotation
/// without an angle shows the right form.
#[test]
fn messages_name_a_missing_directory_and_show_the_rotation_form() {
    let d = tmpdir("messages");
    let o = run(&d, &["render", "-o", "no/such/dir/x.png"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("the directory no/such/dir does not exist"),
        "{e}"
    );
    assert!(!d.join("no").exists());
    let o = run(&d, &["render", "--rotate", "y", "-o", "x.png"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("e.g. y:30"), "{e}");
    assert!(files(&d).is_empty(), "{:?}", files(&d));
}

/// --max-memory takes units: the demo's buffers fit in 64M, not in 64K.
#[test]
fn max_memory_takes_units() {
    let d = tmpdir("units");
    let o = run(&d, &["render", "--max-memory", "64M", "-o", "a.png"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&d, &["render", "--max-memory", "64K", "-o", "b.png"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("memory limit of 65536 bytes") && e.contains("--max-memory 16G"),
        "{e}"
    );
    // Samples that fit (1 376 256 bytes) and a classification that cannot: refused from
    // the blocks that can be visible, before classifying, and nothing written.
    let o = run(&d, &["render", "--max-memory", "1400K", "-o", "k.png"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("the classified volume") && e.contains("blocks"),
        "{e}"
    );
    assert!(!d.join("k.png").exists());
    let o = run(&d, &["render", "--max-memory", "lots", "-o", "c.png"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("examples: 512M"), "{}", stderr(&o));
}

/// A turntable as one file: an animated PNG holds every frame losslessly (each the PNG the
/// numbered route writes), a GIF every frame (quantised), a `%03d` name numbers files as
/// printf does; `.mp4` goes through ffmpeg (here a stand-in that records what it is fed),
/// and without ffmpeg is a clear error that leaves nothing behind.
#[test]
fn turntables_write_as_one_animation() {
    let d = tmpdir("anim");
    let turn = [
        "render",
        "--frames",
        "4",
        "--step-deg",
        "90",
        "--size",
        "40",
    ];
    let run_ok = |extra: &[&str]| {
        let o = run(&d, &[&turn[..], extra].concat());
        assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
    };
    run_ok(&["-o", "f_%03d.png"]);
    run_ok(&["-o", "t.apng", "--fps", "10"]);
    run_ok(&["-o", "t.gif"]);
    let frame = |i: usize| {
        image::open(d.join(format!("f_{i:03}.png")))
            .unwrap()
            .to_rgba8()
    };
    // APNG: four frames, each bitwise the numbered PNG.
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(d.join("t.apng")).unwrap(),
    ));
    let mut reader = dec.read_info().unwrap();
    let ctl = reader.info().animation_control().expect("an animated PNG");
    assert_eq!((ctl.num_frames, ctl.num_plays), (4, 0));
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    for i in 0..4 {
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(
            &buf[..info.buffer_size()],
            frame(i).as_raw().as_slice(),
            "frame {i}"
        );
    }
    // GIF: four frames near the PNGs (a 256-colour palette each).
    use image::AnimationDecoder;
    let gif = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
        std::fs::File::open(d.join("t.gif")).unwrap(),
    ))
    .unwrap();
    let frames = gif.into_frames().collect_frames().unwrap();
    assert_eq!(frames.len(), 4);
    for (i, f) in frames.iter().enumerate() {
        let (a, b) = (f.buffer(), frame(i));
        let err = a
            .as_raw()
            .iter()
            .zip(b.as_raw())
            .map(|(x, y)| (*x as f64 - *y as f64).abs())
            .sum::<f64>()
            / a.as_raw().len() as f64;
        assert!(err < 6.0, "GIF frame {i} is {err} grey levels off");
    }
    // MP4 without ffmpeg: a clear usage error, no file.
    let empty = d.join("no-tools");
    std::fs::create_dir_all(&empty).unwrap();
    let o = bin()
        .current_dir(&d)
        .env("PATH", &empty)
        .args([&turn[..], &["-o", "t.mp4"]].concat())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("needs ffmpeg"), "{}", stderr(&o));
    assert!(!d.join("t.mp4").exists());
    // A stand-in ffmpeg that writes what it is fed to its last argument: 4 frames of
    // 40 x 40 RGBA reach it, and the output is renamed into place.
    let fake = d.join("tools");
    std::fs::create_dir_all(&fake).unwrap();
    let script = fake.join("ffmpeg");
    std::fs::write(
        &script,
        "#!/bin/sh\nfor last; do :; done\ncat > \"$last\"\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let o = bin()
        .current_dir(&d)
        .env("PATH", format!("{}:/usr/bin:/bin", fake.display()))
        .args([&turn[..], &["-o", "t.mp4"]].concat())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::metadata(d.join("t.mp4")).unwrap().len(),
        4 * 40 * 40 * 4
    );
    // Animations are 8-bit.
    let o = run(&d, &[&turn[..], &["-o", "x.gif", "--bits", "16"]].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn crop_and_clip_planes_cut_the_render_and_survive_a_scene_file() {
    let d = tmpdir("cut");
    let o = run(
        &d,
        &["phantom", "shepp-logan", "--size", "48", "-o", "p.nrrd"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let base = ["render", "p.nrrd", "--rotate", "y:30", "--size", "96"];
    let with = |extra: &[&str], out: &str| {
        let args = [&base[..], extra, &["-o", out]].concat();
        let o = run(&d, &args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        std::fs::read(d.join(out)).unwrap()
    };
    let whole = with(&[], "whole.png");
    // Voxels, millimetres and open ends; negative plane offsets without `=`.
    let cuts = [
        "--crop",
        "4:44,:,10mm:",
        "--clip",
        "1,0,0.5,-3",
        "--clip",
        "0,-1,0,8",
    ];
    let cut = with(&cuts, "cut.png");
    assert_ne!(whole, cut);
    let nothing = with(&["--crop", ":,:,:"], "all.png");
    assert_eq!(whole, nothing, "a crop of everything changes nothing");
    // The same cut through a scene file written from the flags.
    let args = [&base[..], &cuts, &["--write-scene", "cut.toml"]].concat();
    let o = run(&d, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let toml = std::fs::read_to_string(d.join("cut.toml")).unwrap();
    assert!(toml.contains("crop = \"4:44,:,10mm:\""), "{toml}");
    let o = run(&d, &["render", "--scene", "cut.toml", "-o", "scene.png"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(d.join("scene.png")).unwrap(), cut);
    // Nonsense, a crop past the volume too: a usage error naming the problem.
    let seven: Vec<&str> = ["--clip", "1,0,0,0"].repeat(7);
    for (extra, code, want) in [
        (vec!["--crop", "4:44,:"], 2, "three ranges"),
        (vec!["--crop", "a:4,:,:"], 2, "not a number"),
        (vec!["--clip", "0,0,0,1"], 2, "must not be zero"),
        (vec!["--clip", "1,2,3"], 2, "not four"),
        (seven, 2, "at most 6"),
        (vec!["--crop", "60:,:,:"], 2, "keeps no voxel along x"),
    ] {
        let args = [&base[..], &extra[..], &["-o", "bad.png"]].concat();
        let o = run(&d, &args);
        assert_eq!(o.status.code(), Some(code), "{extra:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(want), "{extra:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
        assert!(!d.join("bad.png").exists());
    }
}

#[test]
fn compare_runs_the_methods_asked_for_against_the_reference_asked_for() {
    let d = tmpdir("compare-methods");
    let o = run(&d, &["phantom", "ml", "--size", "16", "-o", "ml.nrrd"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(
        &d,
        &[
            "compare",
            "ml.nrrd",
            "--size",
            "24",
            "--reps",
            "1",
            "--methods",
            "sw-ss2-z4,rc-pre-step0.5",
            "--reference",
            "preintegrated",
            "--csv",
            "r.csv",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("pre-integrated reference"), "{out}");
    let csv = std::fs::read_to_string(d.join("r.csv")).unwrap();
    let methods: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    // Two methods on each of the three standard views (the phantom's view is the axis one).
    assert_eq!(
        methods,
        ["shear-warp-ss2-z4", "raycast-pre"].repeat(3),
        "{csv}"
    );
}

/// Renders the demo with `flags` (written to a scene, then rendered from it) and with `base`
/// alone, and checks that the scene records `line` and that the two pictures are as bright
/// and not the same.
fn a_flag_kept_in_the_scene(tag: &str, base: &[&str], flags: &[&str], line: &str) {
    let d = tmpdir(tag);
    let o = run(
        &d,
        &[&["render"], base, flags, &["--write-scene", "s.toml"]].concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let scene = std::fs::read_to_string(d.join("s.toml")).unwrap();
    assert!(scene.contains(line), "{scene}");
    let o = run(&d, &["render", "--scene", "s.toml", "-o", "with.png"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&d, &[&["render"], base, &["-o", "without.png"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let (a, b) = (
        image::open(d.join("with.png")).unwrap().to_luma8(),
        image::open(d.join("without.png")).unwrap().to_luma8(),
    );
    let mean = |i: &image::GrayImage| i.pixels().map(|p| p[0] as f64).sum::<f64>() / i.len() as f64;
    assert!(
        (mean(&a) - mean(&b)).abs() < 0.2 * mean(&b),
        "{} {}",
        mean(&a),
        mean(&b)
    );
    assert!(a.pixels().zip(b.pixels()).any(|(p, q)| p[0] != q[0]));
}

#[test]
fn preintegrated_renders_and_is_kept_in_the_scene() {
    // The demo's head, pre-integrated: as bright a picture as the classic one, not the same.
    a_flag_kept_in_the_scene(
        "preintegrated",
        &[],
        &["--preintegrated"],
        "preintegrated = true",
    );
}

#[test]
fn normals_per_sample_render_and_are_kept_in_the_scene() {
    // The demo's head shaded by other normals: as bright a picture, not the same one.
    a_flag_kept_in_the_scene(
        "sample-normals",
        &["--preintegrated"],
        &["--sample-normals"],
        "sample_normals = true",
    );
}

#[test]
fn shadows_render_and_are_kept_in_the_scene() {
    let d = tmpdir("shadows");
    // The demo lit from the lower right, 31° from the view: the scalp's cut edge shadows
    // the brain below it.
    let light = ["--light", "-0.5,-0.3,1"];
    let o = run(
        &d,
        &[
            &["render", "--shadow-bias", "3", "--write-scene", "s.toml"],
            &light[..],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let scene = std::fs::read_to_string(d.join("s.toml")).unwrap();
    assert!(scene.contains("shadows = true"), "{scene}");
    assert!(scene.contains("shadow_bias = 3"), "{scene}");
    let o = run(&d, &["render", "--scene", "s.toml", "-o", "shadow.png"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&d, &[&["render", "-o", "plain.png"], &light[..]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let (a, b) = (
        image::open(d.join("shadow.png")).unwrap().to_luma8(),
        image::open(d.join("plain.png")).unwrap().to_luma8(),
    );
    // Shadows only take light away.
    let mean = |i: &image::GrayImage| i.pixels().map(|p| p[0] as f64).sum::<f64>() / i.len() as f64;
    assert!(mean(&a) < 0.97 * mean(&b), "{} {}", mean(&a), mean(&b));
    let brighter = a
        .pixels()
        .zip(b.pixels())
        .filter(|(p, q)| p[0] > q[0] + 1)
        .count();
    assert_eq!(brighter, 0, "pixels brighter with shadows");
}

#[test]
fn a_turntable_whose_shadow_light_fails_on_a_frame_writes_no_frame() {
    // VolPack's view turning about y: by some frame this light, 36° from the view, runs
    // nearly along the slices, which one-pass shadows refuse; the frames are checked first.
    let d = tmpdir("shadow-turn");
    let o = run(
        &d,
        &[
            "render",
            "--light",
            "0.6,-0.4,1",
            "--shadows",
            "--frames",
            "72",
            "-o",
            "f_%03d.png",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("principal axis"), "{}", stderr(&o));
    assert!(files(&d).is_empty(), "left behind: {:?}", files(&d));
}

#[test]
fn a_volume_that_cannot_be_mapped_is_read_from_its_pipe() {
    use std::io::Write;
    use std::process::Stdio;
    // Standard input is a pipe: it cannot be mapped, so it is read; its content says .den.
    let mut child = bin()
        .args(["info", "/dev/stdin"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let feed = std::thread::spawn(move || stdin.write_all(shearwarp::DEMO_DEN));
    let out = child.wait_with_output().unwrap();
    feed.join().unwrap().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("128 x 128 x 84"), "{text}");
}
