//! Rerun recordings of one estimated frame (`estimate --rrd out.rrd`;
//! feature `viz`): the camera, the RGB image, the metric depth, each object's back-projected
//! masked points, its 9D box and its axes, all in the OpenCV camera frame of CONVENTIONS §1.
//!
//! Frames and entities (metres throughout; `camera_from_object` as in [`Pose9D`]):
//! - `world`: the camera frame itself (the camera sits at the origin), marked with
//!   `ViewCoordinates::RDF` (x right, y down, z forward — OpenCV, CONVENTIONS §1);
//! - `world/camera`: an identity `Transform3D` (camera at the world origin) and a `Pinhole` with the
//!   frame's `fx, fy` and image size. Rerun puts pixel *corners* at integer coordinates (the centre
//!   of the top-left pixel is `(0.5, 0.5)`), CONVENTIONS §1 puts pixel *centres* there, so the logged
//!   principal point is `(cx + 0.5, cy + 0.5)`: the same camera, rays through the same pixels;
//! - `world/camera/rgb`: the RGB image (`Image`, RGB8);
//! - `world/camera/depth`: the depth (`DepthImage`, f32 metres, `meter = 1`; invalid pixels 0);
//! - `world/objects/<i>/points`: object `i`'s masked pixels with depth in `(0, max_depth]`
//!   back-projected with the intrinsics (`Points3D`, camera frame, coloured from the RGB image) —
//!   the same valid points the estimator samples from (CONVENTIONS §2);
//! - `world/objects/<i>/box`: the estimated box (`Boxes3D`: centre = `translation`, half sizes =
//!   `size / 2`, rotation = `rotation` as a quaternion), labelled `object <i>` (plus the class when
//!   known), coloured like the PNG overlay ([`crate::tools::overlay::BOX_COLOURS`]);
//! - `world/objects/<i>/axes`: the object's x, y, z axes from the box centre (`Arrows3D`, red,
//!   green, blue, half the longest side long, as in the overlay).
//!
//! Objects whose estimation failed get their points but no box. Everything is logged at
//! `frame = <frame_index>` on a sequence timeline, except `world`'s view coordinates (static).

use std::path::Path;

use rerun::{
    Arrows3D, Boxes3D, ChannelDatatype, DepthImage, Image, Pinhole, Points3D, RecordingStream,
    RecordingStreamBuilder, Transform3D, ViewCoordinates,
};

use crate::geometry::Pose9D;
use crate::io::{Frame, Mask};
use crate::tools::overlay::BOX_COLOURS;
use crate::{Error, Result};

/// Rerun application id of the recordings.
pub const APPLICATION_ID: &str = "unipose9d";

/// The root entity: the camera frame, with RDF view coordinates.
pub const WORLD: &str = "world";
/// The camera entity (`Transform3D` + `Pinhole`).
pub const CAMERA: &str = "world/camera";
/// The RGB image entity.
pub const RGB: &str = "world/camera/rgb";
/// The depth image entity.
pub const DEPTH: &str = "world/camera/depth";

/// Entity of object `i`'s back-projected points.
pub fn points_entity(i: usize) -> String {
    format!("world/objects/{i}/points")
}

/// Entity of object `i`'s box.
pub fn box_entity(i: usize) -> String {
    format!("world/objects/{i}/box")
}

/// Entity of object `i`'s axes.
pub fn axes_entity(i: usize) -> String {
    format!("world/objects/{i}/axes")
}

/// One object of a recording.
#[derive(Debug, Clone)]
pub struct VizObject<'a> {
    /// The instance mask (frame size).
    pub mask: &'a Mask,
    /// The estimate, object → camera; `None` when estimation failed (points only).
    pub camera_from_object: Option<Pose9D>,
    /// The class name, when known (e.g. from ground truth); appended to the label.
    pub class: Option<String>,
}

/// What to log besides the frame and the objects.
#[derive(Debug, Clone, PartialEq)]
pub struct RrdOptions {
    /// Value of the `frame` sequence timeline (e.g. the BOP image id).
    pub frame_index: i64,
    /// Largest valid depth (m) of the logged points; CONVENTIONS §2's default, 10 m.
    pub max_depth: f32,
}

impl Default for RrdOptions {
    fn default() -> Self {
        Self {
            frame_index: 0,
            max_depth: crate::preprocess::PreprocessConfig::default().max_depth,
        }
    }
}

/// Writes a rerun recording (`.rrd`) of one frame and its objects to `path` (module docs list the
/// entities). The file is complete when this returns.
///
/// # Errors
/// [`Error::Io`] naming `path` when the file cannot be created or written; [`Error::ShapeMismatch`]
/// when a mask does not have the frame's size.
pub fn write_rrd(
    path: impl AsRef<Path>,
    frame: &Frame,
    objects: &[VizObject<'_>],
    opts: &RrdOptions,
) -> Result<()> {
    let path = path.as_ref();
    for o in objects {
        frame.check_mask(o.mask)?;
    }
    let fail = |e: &dyn std::fmt::Display| Error::io(path, std::io::Error::other(e.to_string()));
    // `enabled(true)`: an explicit file request is not switched off by the RERUN env variable.
    let rec = RecordingStreamBuilder::new(APPLICATION_ID)
        .enabled(true)
        .save(path)
        .map_err(|e| match e {
            rerun::RecordingStreamError::FileSink(rerun::sink::FileSinkError::CreateFile {
                source,
                ..
            }) => Error::io(path, source),
            e => fail(&e),
        })?;
    log_frame(&rec, frame, objects, opts).map_err(|e| match e {
        Error::Io { source, .. } => Error::io(path, source),
        e => e,
    })?;
    rec.flush_blocking().map_err(|e| fail(&e))?;
    // Dropping the last handle closes the file sink and joins its writer thread.
    drop(rec);
    Ok(())
}

/// Logs one frame and its objects to an open recording (any sink: file, viewer, memory), with the
/// entities of the module docs. Masks must have the frame's size.
///
/// # Errors
/// [`Error::Io`] (path `<recording>`) when the recording rejects a message.
pub fn log_frame(
    rec: &RecordingStream,
    frame: &Frame,
    objects: &[VizObject<'_>],
    opts: &RrdOptions,
) -> Result<()> {
    let fail = |e: rerun::RecordingStreamError| {
        Error::io("<recording>", std::io::Error::other(e.to_string()))
    };
    let (w, h) = (frame.width(), frame.height());
    let k = &frame.intrinsics;

    rec.log_static(WORLD, &ViewCoordinates::RDF())
        .map_err(fail)?;
    rec.set_time_sequence("frame", opts.frame_index);

    // Camera = world: identity extrinsics, OpenCV pinhole (columns of K, rerun pixel convention).
    rec.log(
        CAMERA,
        &Transform3D::from_translation([0.0f32, 0.0, 0.0])
            .with_quaternion(rerun::Quaternion::IDENTITY),
    )
    .map_err(fail)?;
    rec.log(
        CAMERA,
        &Pinhole::new([
            [k.fx as f32, 0.0, 0.0],
            [0.0, k.fy as f32, 0.0],
            [(k.cx + 0.5) as f32, (k.cy + 0.5) as f32, 1.0],
        ])
        .with_resolution([w as f32, h as f32])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF),
    )
    .map_err(fail)?;

    rec.log(
        RGB,
        &Image::from_rgb24(frame.rgb.data.clone(), [w as u32, h as u32]),
    )
    .map_err(fail)?;
    let depth: Vec<f32> = frame
        .depth
        .data
        .iter()
        .map(|&z| if z.is_finite() && z > 0.0 { z } else { 0.0 })
        .collect();
    let depth_bytes: Vec<u8> = depth.iter().flat_map(|z| z.to_le_bytes()).collect();
    rec.log(
        DEPTH,
        &DepthImage::from_data_type_and_bytes(
            depth_bytes,
            [w as u32, h as u32],
            ChannelDatatype::F32,
        )
        .with_meter(1.0),
    )
    .map_err(fail)?;

    for (i, o) in objects.iter().enumerate() {
        let (points, colours) = masked_points(frame, o.mask, opts.max_depth);
        rec.log(
            points_entity(i),
            &Points3D::new(points).with_colors(colours),
        )
        .map_err(fail)?;
        let Some(pose) = &o.camera_from_object else {
            continue;
        };
        let label = match &o.class {
            Some(c) => format!("object {i} ({c})"),
            None => format!("object {i}"),
        };
        let [r, g, b] = BOX_COLOURS[i % BOX_COLOURS.len()];
        let [qw, qx, qy, qz] = pose.quaternion_wxyz();
        let f = |v: glam::DVec3| [v.x as f32, v.y as f32, v.z as f32];
        rec.log(
            box_entity(i),
            &Boxes3D::from_centers_and_half_sizes([f(pose.translation)], [f(pose.size * 0.5)])
                .with_quaternions([rerun::Quaternion::from_xyzw([
                    qx as f32, qy as f32, qz as f32, qw as f32,
                ])])
                .with_colors([rerun::Color::from_rgb(r, g, b)])
                .with_labels([label]),
        )
        .map_err(fail)?;
        let len = 0.5 * pose.size.max_element().max(1e-3);
        let axes = [
            pose.rotation.x_axis,
            pose.rotation.y_axis,
            pose.rotation.z_axis,
        ];
        rec.log(
            axes_entity(i),
            &Arrows3D::from_vectors(axes.map(|a| f(a * len)))
                .with_origins([f(pose.translation); 3])
                .with_colors([
                    rerun::Color::from_rgb(255, 0, 0),
                    rerun::Color::from_rgb(0, 255, 0),
                    rerun::Color::from_rgb(0, 0, 255),
                ]),
        )
        .map_err(fail)?;
    }
    Ok(())
}

/// The masked pixels with depth in `(0, max_depth]`, back-projected (CONVENTIONS §1), and their colours.
fn masked_points(frame: &Frame, mask: &Mask, max_depth: f32) -> (Vec<[f32; 3]>, Vec<rerun::Color>) {
    let w = frame.width();
    let mut points = Vec::new();
    let mut colours = Vec::new();
    for (i, (&m, &z)) in mask.data.iter().zip(&frame.depth.data).enumerate() {
        if m && z > 0.0 && z <= max_depth {
            let (u, v) = (i % w, i / w);
            points.push(frame.intrinsics.back_project(u as f64, v as f64, z));
            let [r, g, b] = frame.rgb.pixel(u, v);
            colours.push(rerun::Color::from_rgb(r, g, b));
        }
    }
    (points, colours)
}
