//! The view bank ("scene positioning", paper §2.1): a silhouette of the mesh from every
//! direction of a Fibonacci sphere, with its descriptors. Stored as `bank.json`
//! (how it was made), `masks.bin` (the bit-packed masks, one after the other) and
//! `views.parquet` (one row of descriptors per view).

use nalgebra::{Matrix3, Vector3};
use polars::prelude::{Column, DataFrame};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::body::SilhouetteBody;
use super::descriptors::{Moments, Rectangle, min_area_rect};
use super::mask::{Mask, words};
use super::raster::Scratch;
use super::simplify::SimplificationInfo;
use super::sphere::{fibonacci, image_axes};

/// Artifact type of a view bank.
pub const VIEW_BANK: &str = "ViewBank";
/// How the bank was made.
pub const BANK_FILE: &str = "bank.json";
/// The masks.
pub const MASKS_FILE: &str = "masks.bin";
/// The descriptors.
pub const VIEWS_FILE: &str = "views.parquet";

/// How the virtual cameras project.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Projection {
    /// Parallel rays along the view direction: a silhouette's pixel count times the pixel
    /// area is the projected area exactly.
    Orthographic,
    /// A pinhole at `distance_m` from the centre (what Open3D's cameras do).
    Perspective,
}

/// `bank.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BankInfo {
    /// Number of views.
    pub views: usize,
    /// Width and height of every mask, px.
    pub resolution_px: usize,
    /// Projection of the virtual cameras.
    pub projection: Projection,
    /// Camera distance from the centre (perspective), m.
    pub distance_m: Option<f64>,
    /// Edge of one pixel at the centre, m (the same for every view).
    pub pixel_size_m: f64,
    /// Area of one pixel, m² (A_ref / n_white,ref of eq. 8).
    pub pixel_area_m2: f64,
    /// The centre of the views in the mesh's coordinates (its centre of volume), m.
    pub centre_m: [f64; 3],
    /// Largest distance of a vertex from the centre, m.
    pub radius_m: f64,
    /// Vertices and faces of the mesh rendered.
    pub mesh_vertices: usize,
    /// See `mesh_vertices`.
    pub mesh_faces: usize,
    /// Whether the mesh is closed (silhouettes from its contour edges) or not (every
    /// face filled).
    pub mesh_closed: bool,
    /// How the image axes of a view follow from its direction.
    pub axes: String,
    /// The simplified mesh the silhouettes were drawn from, and its measured error;
    /// absent when they were drawn from the mesh itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simplification: Option<SimplificationInfo>,
}

/// What a bank is made of: N views of `resolution` px through `projection`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BankSpec {
    /// Number of views.
    pub views: usize,
    /// Width and height of every mask, px.
    pub resolution: usize,
    /// Projection of the virtual cameras.
    pub projection: Projection,
    /// Camera distance from the centre (perspective), m.
    pub distance_m: f64,
}

/// One view's descriptors.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewDescriptor {
    /// Direction from the centre to the virtual camera (unit, body frame).
    pub direction: Vector3<f64>,
    /// White pixels.
    pub pixels: u64,
    /// Hu moments.
    pub hu: [f64; 7],
    /// Centroid and central moments.
    pub moments: Moments,
    /// Minimum-area rectangle, if any pixel is set.
    pub rect: Option<Rectangle>,
    /// Bounding box of the set pixels (x0, y0, x1, y1), ends exclusive.
    pub bbox: Option<(usize, usize, usize, usize)>,
}

/// A rendered bank in memory.
pub struct ViewBank {
    /// `bank.json`.
    pub info: BankInfo,
    /// One mask per view.
    pub masks: Vec<Mask>,
    /// One descriptor per view.
    pub views: Vec<ViewDescriptor>,
}

/// World-to-camera rotation of the camera at `direction` looking at the centre: rows
/// are the image x axis, the image y axis and the viewing direction (−direction).
pub fn view_rotation(direction: &Vector3<f64>) -> Matrix3<f64> {
    let look = -direction;
    let (x, y) = image_axes(&look);
    Matrix3::from_rows(&[x.transpose(), y.transpose(), look.transpose()])
}

/// The edge of a pixel (at the centre) that fits the bounding sphere of `body` into
/// the bank's `resolution` pixels with a small margin.
pub fn pixel_size(body: &SilhouetteBody, spec: &BankSpec) -> f64 {
    let r = body.radius * 1.04;
    let half = match spec.projection {
        Projection::Orthographic => r,
        Projection::Perspective => {
            let s = (r / spec.distance_m).min(0.95);
            r / (1.0 - s * s).sqrt()
        }
    };
    2.0 * half / spec.resolution as f64
}

/// Renders one view into `mask`.
pub fn render_view(
    body: &SilhouetteBody,
    info: &BankInfo,
    direction: &Vector3<f64>,
    mask: &mut Mask,
    pts: &mut Vec<[f64; 2]>,
    scratch: &mut Scratch,
) {
    let rot = view_rotation(direction);
    let c = info.resolution_px as f64 / 2.0;
    match (info.projection, info.distance_m) {
        (Projection::Perspective, Some(d)) => {
            if body
                .project_pinhole(&rot, d, info.pixel_size_m, [c, c], pts)
                .is_none()
            {
                mask.clear();
                return;
            }
        }
        _ => body.project_ortho(&rot, info.pixel_size_m, [c, c], pts),
    }
    body.draw(pts, mask, scratch);
}

/// Descriptors of one mask.
pub fn describe(direction: Vector3<f64>, mask: &Mask) -> ViewDescriptor {
    let moments = Moments::of_mask(mask);
    ViewDescriptor {
        direction,
        pixels: mask.count(),
        hu: moments.hu(),
        moments,
        rect: min_area_rect(mask),
        bbox: mask.bbox(),
    }
}

impl ViewBank {
    /// Renders the bank of `body` (`spec.views` directions, in parallel over views),
    /// drawing the silhouettes from `simplified` where given: a coarser copy of the
    /// body with its measured error.
    pub fn render(
        body: &SilhouetteBody,
        simplified: Option<(&SilhouetteBody, SimplificationInfo)>,
        spec: &BankSpec,
        progress: &(dyn Fn(u64) + Sync),
    ) -> ViewBank {
        let BankSpec {
            views,
            resolution,
            projection,
            distance_m,
        } = *spec;
        let pixel = pixel_size(body, spec);
        let (drawn, simplification) = match simplified {
            Some((b, info)) => (b, Some(info)),
            None => (body, None),
        };
        let info = BankInfo {
            views,
            resolution_px: resolution,
            projection,
            distance_m: (projection == Projection::Perspective).then_some(distance_m),
            pixel_size_m: pixel,
            pixel_area_m2: pixel * pixel,
            centre_m: [body.centre.x, body.centre.y, body.centre.z],
            radius_m: body.radius,
            mesh_vertices: body.mesh.vertices.len(),
            mesh_faces: body.mesh.faces.len(),
            mesh_closed: drawn.uses_contours(),
            axes: "camera at centre + direction, looking along −direction; image x = normalize(−up × look), \
                   y = look × x (down), up = body z (body x within 8° of ±z)"
                .into(),
            simplification,
        };
        let dirs = fibonacci(views);
        let done = std::sync::atomic::AtomicU64::new(0);
        let rendered: Vec<(Mask, ViewDescriptor)> = dirs
            .par_iter()
            .map_init(
                || (Vec::new(), Scratch::default()),
                |(pts, scratch), d| {
                    let mut mask = Mask::new(resolution, resolution);
                    render_view(drawn, &info, d, &mut mask, pts, scratch);
                    let desc = describe(*d, &mask);
                    let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                    if n.is_multiple_of(64) || n == views as u64 {
                        progress(n);
                    }
                    (mask, desc)
                },
            )
            .collect();
        let (masks, views) = rendered.into_iter().unzip();
        ViewBank { info, masks, views }
    }

    /// The descriptor table (`views.parquet`).
    pub fn table(&self) -> Result<DataFrame, String> {
        let v = &self.views;
        let f = |name: &str, g: &dyn Fn(&ViewDescriptor) -> f64| {
            Column::new(name.into(), v.iter().map(g).collect::<Vec<f64>>())
        };
        let pa = self.info.pixel_area_m2;
        let mut cols = vec![
            Column::new("view".into(), (0..v.len() as i64).collect::<Vec<i64>>()),
            f("dx", &|d| d.direction.x),
            f("dy", &|d| d.direction.y),
            f("dz", &|d| d.direction.z),
            Column::new(
                "pixels".into(),
                v.iter().map(|d| d.pixels as i64).collect::<Vec<i64>>(),
            ),
            f("pixel_area_m2", &|_| pa),
            f("area_m2", &|d| d.pixels as f64 * pa),
        ];
        for k in 0..7 {
            cols.push(f(&format!("hu{}", k + 1), &|d| d.hu[k]));
        }
        cols.extend([
            f("rect_angle_deg", &|d| {
                d.rect.map_or(f64::NAN, |r| r.paper_angle_deg())
            }),
            Column::new(
                "rect_long_side".into(),
                v.iter()
                    .map(|d| d.rect.is_some_and(|r| r.paper_side_is_long()))
                    .collect::<Vec<bool>>(),
            ),
            f("rect_ratio", &|d| d.rect.map_or(f64::NAN, |r| r.ratio())),
            f("principal_deg", &|d| {
                d.moments.principal_angle().to_degrees()
            }),
            f("centroid_x_px", &|d| d.moments.cx),
            f("centroid_y_px", &|d| d.moments.cy),
        ]);
        DataFrame::new_infer_height(cols).map_err(|e| format!("views table: {e}"))
    }

    /// The masks, concatenated (`masks.bin`).
    pub fn mask_bytes(&self) -> Vec<u8> {
        self.masks.iter().flat_map(|m| m.to_bytes()).collect()
    }

    /// `bank.json` and the masks of a bank, without descriptors (for export).
    pub fn decode_masks(info_json: &[u8], masks: &[u8]) -> Result<(BankInfo, Vec<Mask>), String> {
        let info: BankInfo =
            serde_json::from_slice(info_json).map_err(|e| format!("{BANK_FILE}: {e}"))?;
        let r = info.resolution_px;
        if r == 0 || r > 1 << 14 || info.views == 0 {
            return Err(format!(
                "{BANK_FILE}: {} views of {r} px is not a bank",
                info.views
            ));
        }
        let per = words(r, r) * 8;
        if masks.len() != per * info.views {
            return Err(format!(
                "{MASKS_FILE}: {} bytes, but {} views of {r}×{r} px need {}",
                masks.len(),
                info.views,
                per * info.views
            ));
        }
        Ok((
            info,
            masks
                .chunks_exact(per)
                .filter_map(|bytes| Mask::from_bytes(r, r, bytes))
                .collect(),
        ))
    }

    /// A bank from its files; the descriptors are recomputed from the masks, so they
    /// cannot disagree with them.
    pub fn decode(info_json: &[u8], masks: &[u8]) -> Result<ViewBank, String> {
        let (info, masks) = ViewBank::decode_masks(info_json, masks)?;
        let dirs = fibonacci(info.views);
        let views = masks
            .par_iter()
            .zip(dirs.par_iter())
            .map(|(m, d)| describe(*d, m))
            .collect();
        Ok(ViewBank { info, masks, views })
    }
}
