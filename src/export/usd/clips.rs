//! The value-clip layout shared by the point cache ([`super::UsdCacheWriter`]) and the surface mesh
//! stage ([`crate::export::surface`]): where the stage, its manifest and its per-frame clips live, the
//! clip-set metadata that lists the finished frames, and the atomic write every file goes through.
//!
//! ```text
//! <dir>/<stem>.<ext>                        top-level stage (rewritten after every frame)
//! <dir>/<stem>.frames/<stem>.manifest.<e>   clip manifest (written once)
//! <dir>/<stem>.frames/<stem>.0001.<e>       one value clip per finished frame
//! ```
//!
//! `<ext>` is the stage's own (`usda`, `usdc` or `usd`); `<e>` is `usda` for text and `usdc` for crate.

use std::borrow::Cow;
use std::fs::{self, File};
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use super::UsdError;
use crate::usd::{Encoding, Layer, Value};

/// The one clip set the writers author on `/World`. `default` is the set `UsdClipsAPI` reads and writes
/// when no set name is given.
pub(crate) const CLIP_SET: &str = "default";

/// Where a clip-based stage's files go, and in which encoding.
#[derive(Debug, Clone)]
pub(crate) struct ClipLayout {
    /// The top-level stage, as given.
    pub stage: PathBuf,
    /// `<dir>/<stem>.frames`.
    pub frames_dir: PathBuf,
    /// The stage's file name without extension.
    pub stem: String,
    /// The encoding of every file of the stage.
    pub encoding: Encoding,
}

impl ClipLayout {
    /// Checks the stage's file name (`.usda`, `.usdc` or `.usd`; no `@` or control characters) and
    /// creates its directory and the frames directory.
    pub fn create(path: &Path) -> Result<Self, UsdError> {
        let invalid = |reason: String| UsdError::InvalidSettings { path: path.to_path_buf(), reason };
        let file_name = path.file_name().and_then(|n| n.to_str()).ok_or_else(|| invalid("the stage path must end in a UTF-8 file name".into()))?;
        let (stem, encoding) = match (file_name.rsplit_once('.'), Encoding::for_file_name(file_name)) {
            (Some((stem, _)), Some(encoding)) if !stem.is_empty() => (stem, encoding),
            _ => return Err(invalid(format!("the stage file name `{file_name}` must end in .usda (text), .usdc or .usd (crate)"))),
        };
        if stem.chars().any(|c| c == '@' || c.is_control()) {
            return Err(invalid(format!("the stage file name `{file_name}` must not contain `@` or control characters")));
        }
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        create_dir(&dir)?;
        let frames_dir = dir.join(format!("{stem}.frames"));
        create_dir(&frames_dir)?;
        Ok(Self { stage: path.to_path_buf(), frames_dir, stem: stem.to_owned(), encoding })
    }

    /// `<stem>.<frame:04>.<e>`.
    pub fn clip_file_name(&self, frame: i64) -> String {
        format!("{}.{frame:04}.{}", self.stem, self.encoding.extension())
    }

    /// The clip of `frame`.
    pub fn clip_path(&self, frame: i64) -> PathBuf {
        self.frames_dir.join(self.clip_file_name(frame))
    }

    /// `<stem>.manifest.<e>`.
    pub fn manifest_file_name(&self) -> String {
        format!("{}.manifest.{}", self.stem, self.encoding.extension())
    }

    /// The manifest.
    pub fn manifest_path(&self) -> PathBuf {
        self.frames_dir.join(self.manifest_file_name())
    }

    /// The frames directory's name relative to the stage, for asset paths.
    pub fn frames_dir_name(&self) -> String {
        format!("{}.frames", self.stem)
    }

    /// Writes `layer` to `target` atomically in the stage's encoding.
    pub fn write(&self, target: &Path, layer: &Layer<'_>) -> Result<(), UsdError> {
        write_atomic(target, |w| self.encoding.write(w, layer))
    }

    /// The frames whose clips (in this layout's encoding) are in the frames directory, increasing.
    pub fn frames_on_disk(&self) -> Result<Vec<i64>, UsdError> {
        let read_error = |error| UsdError::Io { path: self.frames_dir.clone(), error };
        let prefix = format!("{}.", self.stem);
        let suffix = format!(".{}", self.encoding.extension());
        let mut frames = Vec::new();
        for entry in fs::read_dir(&self.frames_dir).map_err(read_error)? {
            let name = entry.map_err(read_error)?.file_name();
            let frame = name.to_str().and_then(|n| n.strip_prefix(&prefix)).and_then(|r| r.strip_suffix(&suffix)).filter(|f| is_frame_number(f));
            if let Some(frame) = frame.and_then(|f| f.parse().ok()) {
                frames.push(frame);
            }
        }
        frames.sort_unstable();
        Ok(frames)
    }

    /// Removes clips (of either encoding) and temporary files of a previous run of the same name, and
    /// the stage's own temporary file.
    pub fn remove_stale_files(&self) -> Result<(), UsdError> {
        self.remove_stale(None)
    }

    /// [`ClipLayout::remove_stale_files`] for a run that continues after frame `last`: only the clips
    /// of later frames go.
    pub fn remove_stale_files_after(&self, last: i64) -> Result<(), UsdError> {
        self.remove_stale(Some(last))
    }

    fn remove_stale(&self, keep_through: Option<i64>) -> Result<(), UsdError> {
        let read_error = |error| UsdError::Io { path: self.frames_dir.clone(), error };
        let stage_tmp = temp_path(&self.stage);
        if stage_tmp.exists() {
            fs::remove_file(&stage_tmp).map_err(|error| UsdError::Io { path: stage_tmp.clone(), error })?;
        }
        let clip_prefix = format!("{}.", self.stem);
        let tmp_prefix = format!(".{}.", self.stem);
        for entry in fs::read_dir(&self.frames_dir).map_err(read_error)? {
            let entry = entry.map_err(read_error)?;
            let file_name = entry.file_name();
            let Some(file_name) = file_name.to_str() else {
                continue;
            };
            let is_clip = file_name
                .strip_prefix(&clip_prefix)
                .and_then(|rest| rest.strip_suffix(".usda").or_else(|| rest.strip_suffix(".usdc")))
                .filter(|f| is_frame_number(f))
                .is_some_and(|f| keep_through.is_none_or(|last| f.parse::<i64>().is_ok_and(|f| f > last)));
            let is_tmp = file_name.starts_with(&tmp_prefix) && file_name.ends_with(".tmp");
            if is_clip || is_tmp {
                let path = entry.path();
                fs::remove_file(&path).map_err(|error| UsdError::Io { path, error })?;
            }
        }
        Ok(())
    }

    /// The `clips` metadata of `/World` listing `frames` (explicit form; see [`super`] for why not
    /// templates): clip `i` is active from frame `frames[i]` and maps stage time to itself.
    pub fn clip_set(&self, frames: &[i64]) -> Value<'static> {
        let dir = self.frames_dir_name();
        let entries = vec![
            (Cow::Borrowed("active"), Value::Vec2ds(frames.iter().enumerate().map(|(i, &f)| [f as f64, i as f64]).collect())),
            (Cow::Borrowed("assetPaths"), Value::Assets(frames.iter().map(|&f| format!("./{dir}/{}", self.clip_file_name(f))).collect())),
            (Cow::Borrowed("manifestAssetPath"), Value::Asset(Cow::Owned(format!("./{dir}/{}", self.manifest_file_name())))),
            (Cow::Borrowed("primPath"), Value::String(Cow::Borrowed("/World"))),
            (Cow::Borrowed("times"), Value::Vec2ds(frames.iter().map(|&f| [f as f64, f as f64]).collect())),
        ];
        Value::Dictionary(vec![(Cow::Borrowed(CLIP_SET), Value::Dictionary(entries))])
    }
}

/// `-?[0-9]+`: what `{frame:04}` produces.
pub(crate) fn is_frame_number(s: &str) -> bool {
    let digits = s.strip_prefix('-').unwrap_or(s);
    !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())
}

pub(crate) fn create_dir(dir: &Path) -> Result<(), UsdError> {
    fs::create_dir_all(dir).map_err(|error| UsdError::CreateDir { path: dir.to_path_buf(), error })?;
    if !dir.is_dir() {
        return Err(UsdError::CreateDir { path: dir.to_path_buf(), error: io::Error::other("exists and is not a directory") });
    }
    Ok(())
}

/// `.<file name>.tmp` next to `target`: same directory (so the rename is atomic), hidden, and matching no
/// clip or stage pattern.
pub(crate) fn temp_path(target: &Path) -> PathBuf {
    let name = target.file_name().unwrap_or_default().to_string_lossy();
    target.with_file_name(format!(".{name}.tmp"))
}

/// Writes `target` through a 1 MiB `BufWriter` into its temp file, `fsync`s it, renames it over `target`
/// and syncs the directory. On any failure the temp file is removed and `target` is untouched.
pub(crate) fn write_atomic(target: &Path, render: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>) -> Result<(), UsdError> {
    let tmp = temp_path(target);
    let result = (|| {
        let mut w = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
        render(&mut w)?;
        let file = w.into_inner().map_err(io::IntoInnerError::into_error)?;
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, target)
    })();
    if let Err(error) = result {
        let _ = fs::remove_file(&tmp);
        return Err(UsdError::Io { path: target.to_path_buf(), error });
    }
    sync_parent_dir(target);
    Ok(())
}

/// Makes the rename durable across a power loss (a killed process needs no sync: the kernel has the
/// data). Best effort: some file systems refuse to sync a directory, which does not make the cache wrong.
fn sync_parent_dir(target: &Path) {
    #[cfg(unix)]
    if let Some(dir) = target.parent() {
        let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    #[cfg(not(unix))]
    let _ = target;
}
