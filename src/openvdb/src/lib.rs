//! A small binding to the system OpenVDB 10: narrow-band level sets from particles
//! (`tools::ParticlesToLevelSet`), level-set filtering (`tools::LevelSetFilter`), a temperature
//! grid on the level set's active voxels, blosc-compressed `.vdb` writing, and surface meshes
//! (`tools::volumeToMesh`).
//!
//! The C++ side (`cpp/shim.cpp`) exposes a plain C ABI with opaque handles; every entry point
//! catches every C++ exception and returns a status code and a message. This crate owns the
//! handles ([`LevelSet`] frees its grids on drop) and turns status codes into [`OpenVdbError`].

use std::ffi::{CString, c_char, c_int};
use std::path::Path;
use std::ptr::NonNull;

mod read;
pub use read::read_level_set_mesh;

mod ffi {
    use std::ffi::{c_char, c_int};

    #[repr(C)]
    pub struct vm_level_set {
        _private: [u8; 0],
    }
    #[repr(C)]
    pub struct vm_mesh {
        _private: [u8; 0],
    }

    unsafe extern "C" {
        pub fn vm_level_set_from_particles(
            xyz: *const f32,
            count: usize,
            particle_radius: f64,
            voxel_size: f64,
            half_width_voxels: f64,
            out: *mut *mut vm_level_set,
            too_small: *mut usize,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_free(level_set: *mut vm_level_set);
        pub fn vm_level_set_filter(
            level_set: *mut vm_level_set,
            operation: c_int,
            width: c_int,
            iterations: c_int,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_offset(
            level_set: *mut vm_level_set,
            distance: f64,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_sample(
            level_set: *const vm_level_set,
            xyz: *const f64,
            count: usize,
            out: *mut f32,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_active_voxel_count(level_set: *const vm_level_set) -> usize;
        pub fn vm_level_set_active_voxels(
            level_set: *const vm_level_set,
            ijk: *mut i32,
            capacity: usize,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_set_temperature(
            level_set: *mut vm_level_set,
            values: *const f32,
            count: usize,
            background: f32,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_write(
            level_set: *const vm_level_set,
            path: *const c_char,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_to_mesh(
            level_set: *const vm_level_set,
            adaptivity: f64,
            out: *mut *mut vm_mesh,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_mesh_sizes(mesh: *const vm_mesh, points: *mut usize, triangles: *mut usize, quads: *mut usize);
        pub fn vm_mesh_copy(mesh: *const vm_mesh, points: *mut f32, triangles: *mut u32, quads: *mut u32);
        pub fn vm_mesh_free(mesh: *mut vm_mesh);
    }
}

/// What went wrong inside OpenVDB or at the boundary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Status {
    /// An argument the shim refused (null handle, non-positive size, ...).
    InvalidArgument,
    /// An `openvdb::Exception` other than an I/O error.
    OpenVdb,
    /// An `openvdb::IoError` (cannot open or write the file).
    Io,
    /// Any other C++ exception (e.g. `std::bad_alloc`).
    Other,
}

impl Status {
    fn from_code(code: c_int) -> Self {
        match code {
            1 => Status::InvalidArgument,
            2 => Status::OpenVdb,
            3 => Status::Io,
            _ => Status::Other,
        }
    }
}

/// An OpenVDB call that failed: which one, the kind of failure and the C++ message.
#[derive(Debug, Clone, thiserror::Error)]
#[error("OpenVDB {operation} failed ({status:?}): {message}")]
pub struct OpenVdbError {
    /// The operation, e.g. `"write"`.
    pub operation: &'static str,
    /// The kind of failure.
    pub status: Status,
    /// The exception's message.
    pub message: String,
}

const MESSAGE_LENGTH: usize = 1024;

/// Calls `f` with a message buffer and turns a non-zero status into an error.
fn call(operation: &'static str, f: impl FnOnce(*mut c_char, usize) -> c_int) -> Result<(), OpenVdbError> {
    let mut buffer = vec![0 as c_char; MESSAGE_LENGTH];
    let code = f(buffer.as_mut_ptr(), MESSAGE_LENGTH);
    if code == 0 {
        return Ok(());
    }
    let bytes: Vec<u8> = buffer.iter().take_while(|&&c| c != 0).map(|&c| c as u8).collect();
    Err(OpenVdbError { operation, status: Status::from_code(code), message: String::from_utf8_lossy(&bytes).into_owned() })
}

/// `LevelSetFilter` operations (OpenVDB `tools/LevelSetFilter.h`); each iteration renormalises
/// the band, so the result stays a signed distance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterOperation {
    /// Box mean of the given width.
    Mean,
    /// Approximate Gaussian of the given width.
    Gaussian,
    /// Median of the given width (slow).
    Median,
    /// Mean-curvature flow (width ignored).
    MeanCurvature,
    /// Laplacian flow (width ignored).
    Laplacian,
}

impl FilterOperation {
    fn code(self) -> c_int {
        match self {
            FilterOperation::Mean => 0,
            FilterOperation::Gaussian => 1,
            FilterOperation::Median => 2,
            FilterOperation::MeanCurvature => 3,
            FilterOperation::Laplacian => 4,
        }
    }
}

/// A narrow-band level set `FloatGrid` named `surface` (class level set, transform a uniform
/// scale by the voxel size, in metres), optionally with a `temperature` grid beside it.
pub struct LevelSet {
    handle: NonNull<ffi::vm_level_set>,
    voxel_size: f64,
}

// The handle owns its grids exclusively; OpenVDB grids may move between threads.
unsafe impl Send for LevelSet {}

/// A polygon surface from [`LevelSet::to_mesh`]: world-space points and outward-facing faces.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceMesh {
    /// Vertex positions, m.
    pub points: Vec<[f32; 3]>,
    /// Triangles (indices into `points`).
    pub triangles: Vec<[u32; 3]>,
    /// Quads (indices into `points`).
    pub quads: Vec<[u32; 4]>,
}

impl LevelSet {
    /// Rasterises spheres of `particle_radius` (m) at `positions` into a level set with
    /// `voxel_size` (m), then rebuilds it (`levelSetRebuild`) as a signed distance on a narrow band
    /// of `half_width_voxels` on each side of the surface.
    /// Returns the level set and the number of particles OpenVDB skipped because their radius is
    /// below its 1.5-voxel minimum.
    pub fn from_particles(
        positions: &[[f32; 3]],
        particle_radius: f64,
        voxel_size: f64,
        half_width_voxels: f64,
    ) -> Result<(Self, usize), OpenVdbError> {
        let mut handle = std::ptr::null_mut();
        let mut too_small = 0usize;
        call("ParticlesToLevelSet", |message, length| unsafe {
            ffi::vm_level_set_from_particles(
                positions.as_ptr().cast(),
                positions.len(),
                particle_radius,
                voxel_size,
                half_width_voxels,
                &mut handle,
                &mut too_small,
                message,
                length,
            )
        })?;
        let handle = NonNull::new(handle).ok_or(OpenVdbError {
            operation: "ParticlesToLevelSet",
            status: Status::Other,
            message: "no grid returned".into(),
        })?;
        Ok((Self { handle, voxel_size }, too_small))
    }

    /// Voxel edge length, m.
    pub fn voxel_size(&self) -> f64 {
        self.voxel_size
    }

    /// Runs `iterations` passes of `operation` with a kernel of `width` voxels.
    pub fn filter(&mut self, operation: FilterOperation, width: u32, iterations: u32) -> Result<(), OpenVdbError> {
        let width = c_int::try_from(width.max(1)).unwrap_or(c_int::MAX);
        let iterations = c_int::try_from(iterations).unwrap_or(c_int::MAX);
        call("LevelSetFilter", |message, length| unsafe {
            ffi::vm_level_set_filter(self.handle.as_ptr(), operation.code(), width, iterations, message, length)
        })
    }

    /// The signed distance (m, negative inside) at world points, trilinearly interpolated; the
    /// background (± half width) beyond the band.
    pub fn sample(&self, points: &[[f64; 3]]) -> Result<Vec<f32>, OpenVdbError> {
        let mut out = vec![0.0f32; points.len()];
        call("sample", |message, length| unsafe {
            ffi::vm_level_set_sample(self.handle.as_ptr(), points.as_ptr().cast(), points.len(), out.as_mut_ptr(), message, length)
        })?;
        Ok(out)
    }

    /// Moves the surface by `distance` (m) along its normal: positive shrinks (erodes).
    pub fn offset(&mut self, distance: f64) -> Result<(), OpenVdbError> {
        call("LevelSetFilter::offset", |message, length| unsafe {
            ffi::vm_level_set_offset(self.handle.as_ptr(), distance, message, length)
        })
    }

    /// Number of voxels in the narrow band.
    pub fn active_voxel_count(&self) -> usize {
        unsafe { ffi::vm_level_set_active_voxel_count(self.handle.as_ptr()) }
    }

    /// Index coordinates of the narrow band's voxels (world position = index × voxel size), in the
    /// order [`LevelSet::set_temperature`] expects its values.
    pub fn active_voxels(&self) -> Result<Vec<[i32; 3]>, OpenVdbError> {
        let mut ijk = vec![[0i32; 3]; self.active_voxel_count()];
        call("active voxels", |message, length| unsafe {
            ffi::vm_level_set_active_voxels(self.handle.as_ptr(), ijk.as_mut_ptr().cast(), ijk.len(), message, length)
        })?;
        Ok(ijk)
    }

    /// Adds (or replaces) a `temperature` grid (°C, class fog volume) with the surface's transform
    /// and narrow-band topology: one value per voxel of [`LevelSet::active_voxels`], in that order;
    /// `background` elsewhere.
    pub fn set_temperature(&mut self, values: &[f32], background: f32) -> Result<(), OpenVdbError> {
        call("temperature grid", |message, length| unsafe {
            ffi::vm_level_set_set_temperature(self.handle.as_ptr(), values.as_ptr(), values.len(), background, message, length)
        })
    }

    /// Writes the grids to `path` with blosc compression and full-precision floats. Not atomic by
    /// itself: write to a temporary name and rename.
    pub fn write(&self, path: &Path) -> Result<(), OpenVdbError> {
        let c_path = CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| OpenVdbError {
            operation: "write",
            status: Status::InvalidArgument,
            message: format!("{} contains a NUL byte", path.display()),
        })?;
        call("write", |message, length| unsafe {
            ffi::vm_level_set_write(self.handle.as_ptr(), c_path.as_ptr(), message, length)
        })
    }

    /// The zero isosurface as polygons (`volumeToMesh`); `adaptivity` in [0, 1] merges flat regions
    /// into fewer, larger faces (0: uniform quads).
    pub fn to_mesh(&self, adaptivity: f64) -> Result<SurfaceMesh, OpenVdbError> {
        let mut handle = std::ptr::null_mut();
        call("volumeToMesh", |message, length| unsafe {
            ffi::vm_level_set_to_mesh(self.handle.as_ptr(), adaptivity, &mut handle, message, length)
        })?;
        let Some(handle) = NonNull::new(handle) else {
            return Err(OpenVdbError { operation: "volumeToMesh", status: Status::Other, message: "no mesh returned".into() });
        };
        let (mut points, mut triangles, mut quads) = (0usize, 0usize, 0usize);
        let mut mesh;
        unsafe {
            ffi::vm_mesh_sizes(handle.as_ptr(), &mut points, &mut triangles, &mut quads);
            mesh = SurfaceMesh {
                points: vec![[0.0; 3]; points],
                triangles: vec![[0; 3]; triangles],
                quads: vec![[0; 4]; quads],
            };
            ffi::vm_mesh_copy(
                handle.as_ptr(),
                mesh.points.as_mut_ptr().cast(),
                mesh.triangles.as_mut_ptr().cast(),
                mesh.quads.as_mut_ptr().cast(),
            );
            ffi::vm_mesh_free(handle.as_ptr());
        }
        Ok(mesh)
    }
}

impl Drop for LevelSet {
    fn drop(&mut self) {
        unsafe { ffi::vm_level_set_free(self.handle.as_ptr()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lattice block of n³ particles at `spacing`, starting at the origin.
    fn block(n: usize, spacing: f32) -> Vec<[f32; 3]> {
        let mut p = Vec::with_capacity(n * n * n);
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    p.push([i as f32 * spacing, j as f32 * spacing, k as f32 * spacing]);
                }
            }
        }
        p
    }

    #[test]
    fn narrow_band_is_three_voxels_each_side_of_a_flat_face() {
        // A 10-particle cube at 1 cm spacing, 5 mm voxels: the band across each face spans
        // 2 × 3 voxels, so the band holds roughly 6 × (face area / voxel²) × 6 voxels.
        let spacing = 0.01;
        let (level_set, skipped) = LevelSet::from_particles(&block(10, spacing), 0.01, 0.005, 3.0).unwrap();
        assert_eq!(skipped, 0);
        let voxels = level_set.active_voxels().unwrap();
        let face_voxels = (0.11f64 / 0.005).powi(2);
        let expected = 6.0 * face_voxels * 6.0;
        let ratio = voxels.len() as f64 / expected;
        // Edges and corners add band voxels that the face estimate leaves out: within 35 %.
        assert!((0.8..1.35).contains(&ratio), "{} voxels, face estimate {expected}", voxels.len());
    }

    #[test]
    fn a_too_small_radius_is_reported_and_bad_arguments_are_errors() {
        let (_, skipped) = LevelSet::from_particles(&block(3, 0.01), 0.001, 0.005, 3.0).unwrap();
        assert_eq!(skipped, 27);
        let err = LevelSet::from_particles(&block(2, 0.01), 0.01, 0.0, 3.0).err().unwrap();
        assert_eq!(err.status, Status::InvalidArgument);
        let (mut level_set, _) = LevelSet::from_particles(&block(3, 0.01), 0.01, 0.005, 3.0).unwrap();
        let err = level_set.set_temperature(&[1.0], 20.0).unwrap_err();
        assert_eq!(err.status, Status::InvalidArgument);
        let err = level_set.write(Path::new("/nonexistent-dir/x.vdb")).unwrap_err();
        assert_eq!(err.status, Status::Io, "{err}");
        assert!(err.message.contains("nonexistent-dir"), "{err}");
    }
}
