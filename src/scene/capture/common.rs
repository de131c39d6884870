//! What the three readers share: resolving names, checking images, poses and orders.

use std::cmp::Ordering;
use std::io::Cursor;

use super::{Camera, Files, Mat3, Vec3};

/// Tolerance of a rotation: `|det − 1|` and every entry of `RᵀR − I`.
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// `rel` (a name the capture gives, relative to its folder `root`) as a name in [`Files`]:
/// `./` and empty segments dropped; absolute names and `..` refused.
pub fn resolve(root: &str, rel: &str) -> Result<String, String> {
    if rel.starts_with('/') || rel.contains('\\') || rel.contains('\0') {
        return Err(format!("{rel:?} must be a relative path with / separators"));
    }
    let mut parts = Vec::new();
    for part in rel.split('/') {
        match part {
            "" | "." => {}
            ".." => return Err(format!("{rel:?} leads outside the capture (`..`)")),
            part => parts.push(part),
        }
    }
    if parts.is_empty() {
        return Err(format!("{rel:?} names no file"));
    }
    Ok(format!("{root}{}", parts.join("/")))
}

/// An image's size from its header alone.
pub fn image_size(files: &Files, name: &str) -> Result<(u32, u32), String> {
    let bytes = files
        .get(name)
        .ok_or_else(|| format!("image {name} is not in the capture"))?;
    image::ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| format!("image {name} is unreadable: {e}"))?
        .into_dimensions()
        .map_err(|e| format!("image {name} is unreadable: {e}"))
}

/// Refuses a camera that contradicts itself or its image (missing, unreadable, another size).
pub fn check_camera_and_image(files: &Files, image: &str, camera: &Camera) -> Result<(), String> {
    camera.check()?;
    let (w, h) = image_size(files, image)?;
    if (w, h) != (camera.width, camera.height) {
        return Err(format!(
            "image {image} is {w}x{h}, its camera says {}x{}",
            camera.width, camera.height
        ));
    }
    Ok(())
}

/// Refuses a matrix that is not a finite proper rotation.
pub fn check_rotation(r: &Mat3) -> Result<(), String> {
    if r.iter().flatten().any(|v| !v.is_finite()) {
        return Err(format!("not finite: {r:?}"));
    }
    let det = determinant(r);
    let mut worst = 0.0f64;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
            let expected = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((dot - expected).abs());
        }
    }
    if (det - 1.0).abs() > ROTATION_TOLERANCE || worst > ROTATION_TOLERANCE {
        return Err(format!(
            "not a rotation (det {det:.4}, RᵀR differs from I by {worst:.4})"
        ));
    }
    Ok(())
}

pub fn determinant(r: &Mat3) -> f64 {
    r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0])
}

pub fn transpose(r: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| r[j][i]))
}

pub fn mul_vec(r: &Mat3, v: &Vec3) -> Vec3 {
    std::array::from_fn(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

/// A matrix whose columns are `x`, `y`, `z`.
pub fn from_columns(x: Vec3, y: Vec3, z: Vec3) -> Mat3 {
    std::array::from_fn(|i| [x[i], y[i], z[i]])
}

/// Natural order of names: runs of digits compare as numbers (`frame_9` before `frame_10`).
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a.as_bytes(), b.as_bytes());
    loop {
        match (a.first(), b.first()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let da = a.iter().take_while(|c| c.is_ascii_digit()).count();
                let db = b.iter().take_while(|c| c.is_ascii_digit()).count();
                let (na, nb) = (trim_zeros(&a[..da]), trim_zeros(&b[..db]));
                let order = na.len().cmp(&nb.len()).then(na.cmp(nb)).then(da.cmp(&db));
                if order != Ordering::Equal {
                    return order;
                }
                (a, b) = (&a[da..], &b[db..]);
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(y);
                }
                (a, b) = (&a[1..], &b[1..]);
            }
        }
    }
}

fn trim_zeros(digits: &[u8]) -> &[u8] {
    let zeros = digits.iter().take_while(|&&c| c == b'0').count();
    &digits[zeros..]
}

/// The median of values (the mean of the middle two for an even count); `None` when empty.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some((v[n / 2 - 1] + v[n / 2]) / 2.0),
    }
}

#[cfg(test)]
pub mod tests {
    use super::*;

    /// A PNG of this size.
    pub fn png(w: u32, h: u32) -> Vec<u8> {
        let mut bytes = Vec::new();
        image::RgbImage::new(w, h)
            .write_to(&mut Cursor::new(&mut bytes), image::ImageFormat::Png)
            .unwrap();
        bytes
    }

    pub fn close(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    #[test]
    fn names_resolve_or_are_refused() {
        assert_eq!(
            resolve("cap/", "./images/a.png").unwrap(),
            "cap/images/a.png"
        );
        assert_eq!(resolve("", "images//a.png").unwrap(), "images/a.png");
        assert!(resolve("", "../a.png").is_err());
        assert!(resolve("", "/a.png").is_err());
        assert!(resolve("", "./").is_err());
    }

    #[test]
    fn natural_order_compares_numbers() {
        let mut names = vec!["f10.png", "f9.png", "f010.png", "a.png", "f1.png"];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(names, ["a.png", "f1.png", "f9.png", "f10.png", "f010.png"]);
    }

    #[test]
    fn rotations_are_checked() {
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(check_rotation(&id).is_ok());
        let scaled = id.map(|r| r.map(|v| v * 1.1));
        assert!(check_rotation(&scaled).unwrap_err().contains("det 1.331"));
        let mirror = [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(check_rotation(&mirror).is_err());
        let nan = [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(check_rotation(&nan).unwrap_err().contains("not finite"));
    }

    #[test]
    fn image_sizes_come_from_headers() {
        let mut files = Files::new();
        files.insert("a.png".into(), png(7, 5));
        files.insert("b.png".into(), b"not an image".to_vec());
        assert_eq!(image_size(&files, "a.png").unwrap(), (7, 5));
        assert!(image_size(&files, "b.png")
            .unwrap_err()
            .contains("unreadable"));
        assert!(image_size(&files, "c.png")
            .unwrap_err()
            .contains("not in the capture"));
        let camera = Camera::with_fov(8, 5, 60.0);
        let e = check_camera_and_image(&files, "a.png", &camera).unwrap_err();
        assert!(e.contains("is 7x5, its camera says 8x5"), "{e}");
    }
}
