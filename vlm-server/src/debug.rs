//! `--debug-out DIR`: annotated frames for a person to look at, `frame-<seq>.png`:
//! every accepted marker outlined in green with a dot on its first (top-left)
//! corner and a line along its heading, labelled with what it is and its floor
//! pose (`R3 1.234,0.567 12°`, `O1 …` for an obstacle); every dropped marker outlined
//! in red with its id and the cause; the frame's stamp, sequence number and counts
//! in the top-left corner.

use std::path::Path;

use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::{imgcodecs, imgproc};
use socioform_vision::detect::Outcome;
use socioform_vision::layout::{Layout, Role};

fn poly(img: &mut Mat, c: &[(f64, f64); 4], colour: Scalar) -> anyhow::Result<()> {
    let pts: Vector<Point> = c
        .iter()
        .map(|&(u, v)| Point::new(u.round() as i32, v.round() as i32))
        .collect();
    let mut all: Vector<Vector<Point>> = Vector::new();
    all.push(pts);
    imgproc::polylines(img, &all, true, colour, 2, imgproc::LINE_AA, 0)?;
    Ok(())
}

fn text(img: &mut Mat, s: &str, at: (f64, f64), colour: Scalar) -> anyhow::Result<()> {
    imgproc::put_text(
        img,
        s,
        Point::new(at.0 as i32, at.1 as i32),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.45,
        colour,
        1,
        imgproc::LINE_AA,
        false,
    )?;
    Ok(())
}

/// Writes one annotated frame.
#[allow(clippy::too_many_arguments)] // one frame's parts, passed as they are
pub fn write(
    dir: &Path,
    seq: u64,
    stamp: f64,
    pixels: &[u8],
    width: u32,
    height: u32,
    layout: &Layout,
    outcome: &Outcome,
) -> anyhow::Result<()> {
    let grey = Mat::new_rows_cols_with_data(height as i32, width as i32, pixels)?;
    let mut img = Mat::default();
    imgproc::cvt_color_def(&grey, &mut img, imgproc::COLOR_GRAY2BGR)?;
    let green = Scalar::new(40.0, 200.0, 40.0, 0.0);
    let red = Scalar::new(40.0, 40.0, 230.0, 0.0);
    let yellow = Scalar::new(0.0, 220.0, 255.0, 0.0);
    for d in &outcome.detections {
        poly(&mut img, &d.corners, green)?;
        let c0 = d.corners[0];
        imgproc::circle(
            &mut img,
            Point::new(c0.0 as i32, c0.1 as i32),
            3,
            yellow,
            -1,
            imgproc::LINE_AA,
            0,
        )?;
        let mid = |a: usize, b: usize| {
            (
                (d.corners[a].0 + d.corners[b].0) / 2.0,
                (d.corners[a].1 + d.corners[b].1) / 2.0,
            )
        };
        let (centre, front) = (mid(0, 2), mid(1, 2));
        imgproc::line(
            &mut img,
            Point::new(centre.0 as i32, centre.1 as i32),
            Point::new(front.0 as i32, front.1 as i32),
            yellow,
            1,
            imgproc::LINE_AA,
            0,
        )?;
        let name = match layout.role(d.marker) {
            Some(Role::Robot(id)) => format!("R{id}"),
            Some(Role::Obstacle { id, .. }) => format!("O{id}"),
            Some(Role::Reference(_)) => format!("ref{}", d.marker),
            None => format!("?{}", d.marker),
        };
        let top = d.corners.iter().map(|c| c.1).fold(f64::MAX, f64::min);
        let left = d.corners.iter().map(|c| c.0).fold(f64::MAX, f64::min);
        text(
            &mut img,
            &format!(
                "{name} {:.3},{:.3} {:.0}deg",
                d.position.x,
                d.position.y,
                d.heading.to_degrees()
            ),
            (left, top - 6.0),
            green,
        )?;
    }
    for d in &outcome.dropped {
        poly(&mut img, &d.corners, red)?;
        let top = d.corners.iter().map(|c| c.1).fold(f64::MAX, f64::min);
        let left = d.corners.iter().map(|c| c.0).fold(f64::MAX, f64::min);
        text(
            &mut img,
            &format!("#{} {}", d.marker, d.cause),
            (left, top - 6.0),
            red,
        )?;
    }
    text(
        &mut img,
        &format!(
            "t={stamp:.2}s seq={seq} markers={} dropped={}",
            outcome.detections.len(),
            outcome.dropped.len()
        ),
        (8.0, 18.0),
        yellow,
    )?;
    let path = dir.join(format!("frame-{seq:06}.png"));
    let ok = imgcodecs::imwrite(path.display().to_string(), &img, &Vector::new())?;
    if !ok {
        anyhow::bail!("OpenCV could not write {}", path.display());
    }
    Ok(())
}
