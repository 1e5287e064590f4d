//! A scene as the `shearwarp render` options that rebuild it: what the viewer's `p` prints.
//! Numbers are written in full (the shortest text that reads back as the same number), so
//! that the command renders the same pixels.

use serde::Serialize;

use shearwarp::Scene;

/// The name a scene file gives an option's value (`composite`, `ct-bone`, `left`).
pub(super) fn name<T: Serialize>(t: &T) -> String {
    match toml::Value::try_from(t) {
        Ok(toml::Value::String(s)) => s,
        _ => String::new(),
    }
}

fn list(v: &[f64]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// `shearwarp render`'s arguments (without the program and subcommand) for `sc`, and the
/// parts of it no option can say (empty when the command is exact).
pub(super) fn render_args(sc: &Scene) -> (Vec<String>, Vec<String>) {
    let mut a: Vec<String> = Vec::new();
    let mut lost = Vec::new();
    let opt = |a: &mut Vec<String>, k: &str, v: String| {
        a.push(k.to_string());
        a.push(v);
    };
    let v = &sc.volume;
    if let Some(p) = &v.path {
        a.push(p.display().to_string());
        a.extend(v.files.iter().map(|f| f.display().to_string()));
    }
    if let (Some(d), Some(t)) = (v.dims, v.sample_type) {
        opt(&mut a, "--dims", format!("{},{},{}", d[0], d[1], d[2]));
        opt(&mut a, "--type", name(&t));
        opt(&mut a, "--endian", name(&v.endian.unwrap_or_default()));
        opt(
            &mut a,
            "--header-bytes",
            v.header_bytes.unwrap_or(0).to_string(),
        );
    }
    if let Some(s) = v.spacing {
        opt(&mut a, "--spacing", list(&s));
    }
    if let Some(x) = &v.array {
        opt(&mut a, "--array", x.clone());
    }
    if let Some(t) = v.frame {
        opt(&mut a, "--frame", t.to_string());
    }
    if let Some(s) = &v.series {
        opt(&mut a, "--series", s.clone());
    }
    if let Some(n) = v.nan {
        opt(&mut a, "--nan", name(&n));
    }

    let t = &sc.transfer;
    if let Some(p) = t.preset {
        opt(&mut a, "--preset", p.name().to_string());
    }
    /// Points `V:A,V:A` (or `V:R:G:B,...`).
    fn points<const N: usize>(p: &[[f64; N]]) -> String {
        p.iter()
            .map(|q| q.map(|x| x.to_string()).join(":"))
            .collect::<Vec<_>>()
            .join(",")
    }
    if let Some(o) = &t.opacity {
        opt(&mut a, "--opacity", points(o));
    }
    if let Some(c) = &t.color {
        opt(&mut a, "--color", points(c));
    }
    if let Some(g) = &t.gradient_opacity {
        opt(&mut a, "--gradient-opacity", points(g));
    }
    if let Some(m) = t.min_opacity {
        opt(&mut a, "--min-opacity", m.to_string());
    }
    if let Some(w) = t.window {
        opt(&mut a, "--window", list(&w));
    }

    if sc.lights.is_empty() {
        a.push("--no-shading".into());
    }
    for l in &sc.lights {
        let [x, y, z] = l.direction;
        let [r, g, b] = l.color;
        opt(&mut a, "--light", list(&[x, y, z, r, g, b]));
    }
    let m = &sc.material;
    let grey = |c: [f64; 3]| (c[0] == c[1] && c[1] == c[2]).then_some(c[0]);
    match (grey(m.ambient), grey(m.diffuse), grey(m.specular)) {
        (Some(am), Some(d), Some(s)) => {
            opt(&mut a, "--material", list(&[am, d, s, m.shininess]));
        }
        _ => lost.push(
            "the material's colour coefficients (--material takes grey ones; use --scene)"
                .to_string(),
        ),
    }
    if sc.two_sided {
        a.push("--two-sided".into());
    }
    match &sc.depth_cue {
        Some(d) => opt(&mut a, "--depth-cue", list(&[d.front, d.density])),
        None => a.push("--no-depth-cue".into()),
    }

    let w = &sc.view;
    if let Some(s) = w.anatomical {
        opt(&mut a, "--view", name(&s));
    }
    for r in &w.rotate {
        opt(&mut a, "--rotate", r.clone());
    }
    opt(&mut a, "--size", format!("{},{}", w.size[0], w.size[1]));
    opt(&mut a, "--zoom", w.zoom.to_string());
    if w.pan != [0.0; 2] {
        opt(&mut a, "--pan", list(&w.pan));
    }
    if let Some(f) = w.perspective {
        opt(&mut a, "--perspective", f.to_string());
    }
    if w.frames > 1 {
        opt(&mut a, "--frames", w.frames.to_string());
        opt(&mut a, "--step-deg", w.step_deg.to_string());
    }

    let r = &sc.render;
    opt(&mut a, "--mode", name(&r.mode));
    opt(&mut a, "--interp", name(&r.interp));
    opt(&mut a, "--max-opacity", r.max_opacity.to_string());
    opt(&mut a, "--supersample", r.supersample.to_string());
    opt(&mut a, "--slice-samples", r.slice_samples.to_string());
    if r.preintegrated {
        a.push("--preintegrated".into());
    }
    if r.sample_normals {
        a.push("--sample-normals".into());
    }
    if r.shadows {
        opt(&mut a, "--shadow-light", r.shadow_light.to_string());
        opt(&mut a, "--shadow-bias", r.shadow_bias.to_string());
    }
    if let Some(c) = &r.crop {
        opt(&mut a, "--crop", c.0.clone());
    }
    for p in &r.clip {
        opt(&mut a, "--clip", list(&p.0));
    }
    let b = r.background;
    opt(
        &mut a,
        "--background",
        b.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(","),
    );
    if r.grey {
        a.push("--grey".into());
    }
    (a, lost)
}

/// `args` as one line a POSIX shell reads back as the same words.
pub(super) fn shell_line(args: &[String]) -> String {
    args.iter()
        .map(|s| {
            let plain = !s.is_empty()
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.,:/=+@%".contains(c));
            if plain {
                s.clone()
            } else {
                format!("'{}'", s.replace('\'', r"'\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cmd {
        #[command(flatten)]
        scene: crate::cli::scene_args::SceneArgs,
    }

    /// The scene the printed arguments describe, read back through `render`'s own options.
    fn reparse(sc: &Scene) -> Scene {
        let (args, lost) = render_args(sc);
        assert!(lost.is_empty(), "{lost:?}");
        let words = std::iter::once("render".to_string()).chain(args.clone());
        let cmd = Cmd::try_parse_from(words).unwrap_or_else(|e| panic!("{args:?}: {e}"));
        cmd.scene.scene().unwrap()
    }

    #[test]
    fn the_demo_and_a_busy_scene_read_back_the_same() {
        let demo = Scene::demo();
        assert_eq!(reparse(&demo), demo);
        let mut sc = Scene::from_toml(
            r#"
            two_sided = true
            [volume]
            path = "data/shepp-logan-64.nrrd"
            spacing = [1.0, 0.5, 1.5]
            nan = "zero"
            [transfer]
            preset = "ct-bone"
            opacity = [[-1000.0, 0.0], [300.5, 0.25], [3071.0, 1.0]]
            color = [[0.0, 0.1, 0.2, 0.3], [100.0, 1.0, 0.9, 0.8]]
            gradient_opacity = [[0.0, 0.0], [20.0, 1.0]]
            min_opacity = 0.01
            window = [40.0, 400.0]
            [[lights]]
            direction = [-0.3, 0.3, 1.0]
            [[lights]]
            direction = [1.0, 0.0, 0.2]
            color = [0.5, 0.25, 0.125]
            [depth_cue]
            front = 1.0
            density = 0.7
            [view]
            anatomical = "left"
            rotate = ["x:0.1", "y:-33.333333333333336", "z:1e-7"]
            size = [300, 200]
            zoom = 1.7
            pan = [-0.125, 0.3]
            [render]
            mode = "composite"
            max_opacity = 0.95
            supersample = 2
            slice_samples = 3
            crop = "10:50,:,5mm:"
            clip = [[0.0, 0.0, 1.0, -3.5]]
            background = [0.1, 0.2, 0.3, 1.0]
            shadows = true
            shadow_light = 1
            shadow_bias = 3
            "#,
            std::path::Path::new("."),
        )
        .unwrap();
        assert_eq!(reparse(&sc), sc);
        sc.lights.clear();
        sc.depth_cue = None;
        sc.render.shadows = false;
        sc.render.shadow_light = 0;
        sc.render.shadow_bias = shearwarp::Shadows::default().bias;
        sc.render.mode = shearwarp::Mode::Mip;
        sc.render.grey = true;
        assert_eq!(reparse(&sc), sc);
        // A colour material has no option: said, not dropped silently.
        sc.material.ambient = [0.1, 0.2, 0.3];
        assert_eq!(render_args(&sc).1.len(), 1);
    }

    #[test]
    fn shell_quoting() {
        let a: Vec<String> = ["render", "my volume.nrrd", "it's", "--rotate", "x:-15"]
            .map(String::from)
            .to_vec();
        assert_eq!(
            shell_line(&a),
            r"render 'my volume.nrrd' 'it'\''s' --rotate x:-15"
        );
    }
}
