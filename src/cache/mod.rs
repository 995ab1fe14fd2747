//! Reading a viscomelt point cache back: the top-level stage's metadata and clip list, and any one
//! frame's samples, from either encoding (text `.usda` or crate `.usdc`/`.usd`).
//!
//! ```no_run
//! use viscomelt::cache::PointCache;
//! let cache = PointCache::open("out/melt.usd".as_ref())?;
//! let frame = cache.read_frame(cache.frames()[0])?;
//! for object in &frame.objects {
//!     println!("{}: {} points, spacing {} m", object.name, object.positions.len(), object.width);
//! }
//! # Ok::<(), viscomelt::cache::CacheError>(())
//! ```
//!
//! It reads what [`crate::export::UsdCacheWriter`] writes: `/World` with an explicit clip set
//! (`assetPaths`, `active`, `times`), one `Points` prim per object, and per clip one time sample of
//! `points`, `ids`, `widths` and the optional `velocities`, `primvars:temperature` and
//! `primvars:phase`. Anything missing or malformed is a [`CacheError`] naming the file and what is
//! wrong; nothing panics, and no buffer is larger than the file it came from can describe.

use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::usd::{FieldValue, LayerData, ReadError, read_layer};

/// Why a point cache could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// A file of the cache could not be read or decoded.
    #[error(transparent)]
    Layer(#[from] ReadError),
    /// A file decoded but does not hold what a point cache holds.
    #[error("point cache {}: {reason}", .path.display())]
    Invalid {
        /// The stage or clip that is wrong.
        path: PathBuf,
        /// What is missing or wrong.
        reason: String,
    },
    /// The frame asked for is not in the cache.
    #[error("point cache {}: frame {frame} is not in the cache (it has {available})", .path.display())]
    NoSuchFrame {
        /// The stage.
        path: PathBuf,
        /// The frame asked for.
        frame: i64,
        /// The frames it has, in words.
        available: String,
    },
}

/// One object's points at one frame, in id order as written.
#[derive(Debug, Clone, PartialEq)]
pub struct CachedObject {
    /// The prim name under `/World`.
    pub name: String,
    /// `points`, m.
    pub positions: Vec<Vec3>,
    /// `velocities`, m/s, when the cache has them.
    pub velocities: Option<Vec<Vec3>>,
    /// `ids`.
    pub ids: Vec<i64>,
    /// `primvars:temperature`, °C, when the cache has it.
    pub temperature: Option<Vec<f32>>,
    /// `primvars:phase` in [0, 1], when the cache has it.
    pub phase: Option<Vec<f32>>,
    /// The particle diameter (`widths`, the particle spacing), m; 0 for an object with no points.
    pub width: f32,
}

/// One frame of the cache.
#[derive(Debug, Clone, PartialEq)]
pub struct CacheFrame {
    /// The frame number (stage time code).
    pub frame: i64,
    /// Its time, s: `(frame - start_frame) / fps`.
    pub time: f64,
    /// Every object, in the stage's order.
    pub objects: Vec<CachedObject>,
}

impl CacheFrame {
    /// The particle spacing (the first non-empty object's `widths`), m.
    pub fn particle_spacing(&self) -> Option<f32> {
        self.objects.iter().find(|o| !o.positions.is_empty()).map(|o| o.width)
    }
}

/// An opened point cache: its stage metadata and clip list. Frames are read on demand.
#[derive(Debug, Clone)]
pub struct PointCache {
    path: PathBuf,
    fps: f64,
    start_frame: i64,
    end_frame: Option<i64>,
    /// `(frame, clip file)` in increasing frame order.
    clips: Vec<(i64, PathBuf)>,
    objects: Vec<String>,
    /// `(frame, .vdb file)` of the level-set volume, when the stage has one.
    volume_files: Vec<(i64, PathBuf)>,
}

impl PointCache {
    /// Opens the top-level stage at `path` (reads no clip).
    pub fn open(path: &Path) -> Result<Self, CacheError> {
        let stage = read_layer(path)?;
        let invalid = |reason: String| CacheError::Invalid { path: path.to_path_buf(), reason };
        let number = |name: &str| stage.field("/", name).and_then(FieldValue::as_f64);
        let fps = number("timeCodesPerSecond").or_else(|| number("framesPerSecond")).unwrap_or(24.0);
        if !(fps.is_finite() && fps > 0.0) {
            return Err(invalid(format!("timeCodesPerSecond is {fps}")));
        }
        let frame_of = |x: f64| (x.is_finite() && x.fract() == 0.0 && x.abs() < 1e15).then_some(x as i64);
        let start_frame = number("startTimeCode").map_or(Some(1), frame_of).ok_or_else(|| invalid("startTimeCode is not a whole frame".into()))?;
        let end_frame = number("endTimeCode").and_then(frame_of);
        if stage.spec("/World").is_none() {
            return Err(invalid("no /World prim".into()));
        }
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let resolve = |asset: &str| -> PathBuf { if Path::new(asset).is_absolute() { PathBuf::from(asset) } else { dir.join(asset) } };

        let mut clips = Vec::new();
        if let Some(set) = stage.field("/World", "clips").and_then(|c| c.entry("default")) {
            let (Some(FieldValue::Assets(assets)), Some(FieldValue::Vec2ds(active))) = (set.entry("assetPaths"), set.entry("active")) else {
                return Err(invalid("the clip set on /World has no assetPaths and active lists".into()));
            };
            for &[time, index] in active {
                let frame = frame_of(time).ok_or_else(|| invalid(format!("clip activation time {time} is not a whole frame")))?;
                let asset = (index >= 0.0 && index.fract() == 0.0).then(|| assets.get(index as usize)).flatten().ok_or_else(|| invalid(format!("clip index {index} is not in assetPaths")))?;
                if clips.last().is_some_and(|&(last, _)| frame <= last) {
                    return Err(invalid(format!("clip activation times do not increase at frame {frame}")));
                }
                clips.push((frame, resolve(asset)));
            }
        }
        let mut objects = Vec::new();
        let mut volume_files = Vec::new();
        for name in stage.prim_children("/World") {
            let prim = format!("/World/{name}");
            match stage.field(&prim, "typeName").and_then(FieldValue::as_str) {
                Some("Points") => objects.push(name),
                Some("Volume") => {
                    if let Some(FieldValue::TimeSamples(samples)) = stage.field(&format!("{prim}/surface.filePath"), "timeSamples") {
                        for (time, value) in samples {
                            if let (Some(frame), Some(file)) = (frame_of(*time), value.as_str()) {
                                volume_files.push((frame, resolve(file)));
                            }
                        }
                    }
                }
                _ => {}
            }
        }
        Ok(Self { path: path.to_path_buf(), fps, start_frame, end_frame, clips, objects, volume_files })
    }

    /// The stage's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frames per second (`timeCodesPerSecond`).
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// `startTimeCode` (1 for caches viscomelt writes).
    pub fn start_frame(&self) -> i64 {
        self.start_frame
    }

    /// `endTimeCode`: the last finished frame, `None` while no frame has finished.
    pub fn end_frame(&self) -> Option<i64> {
        self.end_frame
    }

    /// The finished frames, increasing.
    pub fn frames(&self) -> Vec<i64> {
        self.clips.iter().map(|c| c.0).collect()
    }

    /// The object prim names under `/World`, in order.
    pub fn objects(&self) -> &[String] {
        &self.objects
    }

    /// The `.vdb` file of `frame`'s level set (`surface` grid), when the stage has a volume and names
    /// one for that frame.
    pub fn volume_file(&self, frame: i64) -> Option<&Path> {
        self.volume_files.iter().find(|v| v.0 == frame).map(|v| v.1.as_path())
    }

    /// The time of `frame`, s.
    pub fn time(&self, frame: i64) -> f64 {
        (frame - self.start_frame) as f64 / self.fps
    }

    /// Reads `frame`'s clip: every object's samples at that frame.
    pub fn read_frame(&self, frame: i64) -> Result<CacheFrame, CacheError> {
        let Some((_, clip)) = self.clips.iter().find(|c| c.0 == frame) else {
            let available = match (self.clips.first(), self.clips.last()) {
                (Some(a), Some(b)) => format!("{} frames, {} to {}", self.clips.len(), a.0, b.0),
                _ => "no frames".to_owned(),
            };
            return Err(CacheError::NoSuchFrame { path: self.path.clone(), frame, available });
        };
        let layer = read_layer(clip)?;
        let objects = self.objects.iter().map(|name| read_object(&layer, clip, name, frame)).collect::<Result<_, _>>()?;
        Ok(CacheFrame { frame, time: self.time(frame), objects })
    }
}

/// The sample of `/World/<name>.<attribute>` at `frame` (the clip maps stage time to itself).
fn sample<'a>(layer: &'a LayerData, name: &str, attribute: &str, frame: i64) -> Option<&'a FieldValue> {
    match layer.field(&format!("/World/{name}.{attribute}"), "timeSamples")? {
        FieldValue::TimeSamples(samples) => samples.iter().find(|(t, _)| *t == frame as f64).map(|(_, v)| v),
        _ => None,
    }
}

fn read_object(layer: &LayerData, clip: &Path, name: &str, frame: i64) -> Result<CachedObject, CacheError> {
    let invalid = |reason: String| CacheError::Invalid { path: clip.to_path_buf(), reason: format!("/World/{name}: {reason}") };
    let vec3s = |attribute: &str| -> Result<Option<Vec<Vec3>>, CacheError> {
        match sample(layer, name, attribute, frame) {
            None => Ok(None),
            Some(FieldValue::Vec3fs(v)) => Ok(Some(v.iter().map(|&p| Vec3::from_array(p)).collect())),
            Some(other) => Err(invalid(format!("{attribute} at frame {frame} is not a float3 array but {}", describe(other)))),
        }
    };
    let floats = |attribute: &str| -> Result<Option<Vec<f32>>, CacheError> {
        match sample(layer, name, attribute, frame) {
            None => Ok(None),
            Some(FieldValue::Floats(v)) => Ok(Some(v.clone())),
            Some(other) => Err(invalid(format!("{attribute} at frame {frame} is not a float array but {}", describe(other)))),
        }
    };
    let positions = vec3s("points")?.ok_or_else(|| invalid(format!("no points sample at frame {frame}")))?;
    let n = positions.len();
    let ids = match sample(layer, name, "ids", frame) {
        Some(FieldValue::Int64s(v)) => v.clone(),
        Some(FieldValue::Ints(v)) => v.iter().map(|&i| i64::from(i)).collect(),
        Some(other) => return Err(invalid(format!("ids is {}", describe(other)))),
        None => return Err(invalid(format!("no ids sample at frame {frame}"))),
    };
    let widths = floats("widths")?.ok_or_else(|| invalid(format!("no widths sample at frame {frame}")))?;
    let velocities = vec3s("velocities")?;
    let temperature = floats("primvars:temperature")?;
    let phase = floats("primvars:phase")?;
    for (attribute, len) in [("ids", Some(ids.len())), ("widths", Some(widths.len())), ("velocities", velocities.as_ref().map(Vec::len)), ("primvars:temperature", temperature.as_ref().map(Vec::len)), ("primvars:phase", phase.as_ref().map(Vec::len))] {
        if let Some(len) = len
            && len != n
        {
            return Err(invalid(format!("{attribute} has {len} values for {n} points")));
        }
    }
    let width = widths.first().copied().unwrap_or(0.0);
    if n > 0 && !(width.is_finite() && width > 0.0) {
        return Err(invalid(format!("widths[0] is {width}")));
    }
    Ok(CachedObject { name: name.to_owned(), positions, velocities, ids, temperature, phase, width })
}

fn describe(value: &FieldValue) -> String {
    let text = format!("{value:?}");
    let head: String = text.chars().take(40).collect();
    if head.len() < text.len() { format!("{head}…") } else { head }
}
