//! The dataset format's file helpers: .npy round trip and errors, JSON errors.

use geoaware::data::format::*;

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn npy_round_trip_and_errors() {
    let d = tmpdir("npy");
    let p = d.join("poses.npy");
    let data: Vec<f32> = (0..2 * 17 * 3).map(|i| i as f32 * 0.5).collect();
    write_npy_f32(&p, &[2, 17, 3], &data).unwrap();
    let (shape, back) = read_npy_f32(&p).unwrap();
    assert_eq!(shape, vec![2, 17, 3]);
    assert_eq!(back, data);
    // Truncated data names the file and the sizes.
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 4]).unwrap();
    let e = read_npy_f32(&p).unwrap_err().to_string();
    assert!(e.contains("poses.npy") && e.contains("bytes"), "{e}");
    std::fs::write(&p, b"hello").unwrap();
    assert!(read_npy_f32(&p).unwrap_err().to_string().contains("magic"));
}

#[test]
fn camera_json_errors_name_file_and_field() {
    let d = tmpdir("json");
    let p = d.join("cameras.json");
    std::fs::write(&p, r#"[{"name": "c0", "width": 256, "height": 256, "K": [[1,0,0],[0,1,0],[0,0,1]], "R": [[1,0,0],[0,1,0]], "t": [0,0,0]}]"#).unwrap();
    let e = read_json::<Vec<CameraJson>>(&p).unwrap_err().to_string();
    assert!(e.contains("cameras.json"), "{e}");
    std::fs::write(&p, r#"[{"name": "c0", "width": 256, "height": 256, "K": [[1,0,0],[0,1,0],[0,0,1]], "R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0,0,0], "focal": 3}]"#).unwrap();
    let e = read_json::<Vec<CameraJson>>(&p).unwrap_err().to_string();
    assert!(e.contains("focal"), "{e}");
}
