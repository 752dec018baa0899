use super::*;

fn sample() -> HeightField {
    HeightField::centred(33, 1.6, |x, y| {
        0.02 * (7.0 * x).sin() * (5.0 * y).cos() - 0.01
    })
}

#[test]
fn height_is_the_mesh_height() {
    let hf = sample();
    let m = hf.to_mesh();
    m.validate(Path::new("hf")).unwrap();
    let bf = crate::geometry::brute::BruteForce::new(vec![m]);
    use crate::geometry::{Ray, RayQuery};
    for k in 0..200 {
        let x = -0.79 + 1.58 * ((k * 37) % 200) as f64 / 200.0;
        let y = -0.79 + 1.58 * ((k * 91) % 200) as f64 / 200.0;
        let r = Ray::new(Vec3::new(x as f32, y as f32, 1.0), Vec3::NEG_Z);
        let h = bf.intersect(&r, 0.0, 10.0).unwrap();
        let z = 1.0 - h.t;
        assert!(
            (z - hf.height(x, y)).abs() < 1e-5,
            "{z} vs {}",
            hf.height(x, y)
        );
    }
    let n = hf.normal(0.0, 0.0);
    assert!(n.z > 0.8 && (n.length() - 1.0).abs() < 1e-5);
}

#[test]
fn png_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let hf = sample();
    let p = dir.path().join("h.png");
    let scale = 1e-6; // 1 nm per count
    let lo = save_png(&p, &hf, scale).unwrap();
    let back = load_png(&p, hf.dx, scale).unwrap();
    assert_eq!((back.nx, back.ny), (hf.nx, hf.ny));
    for k in 0..hf.z.len() {
        assert!((back.z[k] + lo - hf.z[k]).abs() < 1e-6, "{k}");
    }
    assert!((back.x0 - hf.x0).abs() < 1e-12);
}

#[test]
fn text_round_trips_and_errors() {
    let dir = tempfile::tempdir().unwrap();
    let hf = HeightField::centred(5, 0.4, |x, y| x + 2.0 * y);
    // matrix, rows top (+y) first
    let mut s = String::from("# heights in um\n");
    for j in (0..5).rev() {
        let row: Vec<String> = (0..5)
            .map(|i| format!("{}", hf.z[j * 5 + i] * 1000.0))
            .collect();
        s += &(row.join(" ") + "\n");
    }
    let p = dir.path().join("m.txt");
    std::fs::write(&p, &s).unwrap();
    let m = load_text(&p, TextFormat::Auto, 0.1, 1.0, 1e-3).unwrap();
    for k in 0..25 {
        assert!((m.z[k] - hf.z[k]).abs() < 1e-6);
    }
    // x y z rows in micrometres
    let mut s = String::new();
    for j in 0..5 {
        for i in 0..5 {
            s += &format!(
                "{} {} {}\n",
                i as f64 * 100.0,
                j as f64 * 100.0,
                hf.z[j * 5 + i] * 1000.0
            );
        }
    }
    let p = dir.path().join("xyz.txt");
    std::fs::write(&p, &s).unwrap();
    let x = load_text(&p, TextFormat::Auto, 0.0, 1e-3, 1e-3).unwrap();
    assert_eq!((x.nx, x.ny), (5, 5));
    assert!((x.dx - 0.1).abs() < 1e-12);
    for k in 0..25 {
        assert!((x.z[k] - hf.z[k]).abs() < 1e-6);
    }
    // errors
    let bad = |name: &str, text: &str, fmt: TextFormat, want: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        let e = load_text(&p, fmt, 0.01, 1.0, 1e-3).unwrap_err().to_string();
        assert!(e.contains(want) && e.contains(name), "{name}: {e}");
    };
    bad(
        "ragged.txt",
        "1 2 3\n4 5\n",
        TextFormat::Matrix,
        "row 2 has 2",
    );
    bad("nan.txt", "1 2\nnan 4\n", TextFormat::Matrix, "not finite");
    bad("word.txt", "1 2\nx 4\n", TextFormat::Matrix, "bad number");
    bad(
        "nonuni.txt",
        "0 0 1\n1 0 1\n3 0 1\n0 1 1\n1 1 1\n3 1 1\n",
        TextFormat::Xyz,
        "non-uniform x",
    );
    bad(
        "holes.txt",
        "0 0 1\n1 0 1\n0 1 1\n",
        TextFormat::Xyz,
        "not a full grid",
    );
    bad("tiny.txt", "1\n", TextFormat::Matrix, "at least 2");
    let p = dir.path().join("m.txt");
    assert!(load_text(&p, TextFormat::Matrix, 50.0, 1.0, 1e-3)
        .unwrap_err()
        .to_string()
        .contains("absurd"));
    assert!(load_text(&p, TextFormat::Matrix, 0.01, 1.0, 1.0)
        .unwrap_err()
        .to_string()
        .contains("absurd"));
}
