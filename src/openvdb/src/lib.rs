//! A small binding to the system OpenVDB 10: narrow-band level sets from leaf buffers the caller
//! computes ([`LevelSet::from_leaves`]), level-set filtering (`tools::LevelSetFilter`), a
//! temperature grid on the level set's active voxels, blosc-compressed `.vdb` writing, and surface
//! meshes (`tools::volumeToMesh`).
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
        pub fn vm_level_set_from_leaves(
            origins: *const i32,
            values: *const *const f32,
            masks: *const u64,
            leaf_count: usize,
            voxel_size: f64,
            half_width_voxels: f64,
            out: *mut *mut vm_level_set,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_free(level_set: *mut vm_level_set);
        pub fn vm_level_set_filter(
            level_set: *mut vm_level_set,
            operation: c_int,
            width: c_int,
            iterations: c_int,
            erosion: f64,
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
        pub fn vm_level_set_leaf_count(level_set: *const vm_level_set) -> usize;
        pub fn vm_level_set_leaf_origins(
            level_set: *const vm_level_set,
            xyz: *mut i32,
            capacity: usize,
            message: *mut c_char,
            message_length: usize,
        ) -> c_int;
        pub fn vm_level_set_raise(
            level_set: *mut vm_level_set,
            origins: *const i32,
            bounds: *const f32,
            count: usize,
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

/// One leaf of 8³ voxels for [`LevelSet::from_leaves`].
#[derive(Debug, Clone, Copy)]
pub struct LeafBuffer<'a> {
    /// Index coordinates of the leaf's voxel (0, 0, 0), multiples of 8.
    pub origin: [i32; 3],
    /// Signed distance per voxel, m, at offset 64 x + 8 y + z.
    pub values: &'a [f32; 512],
    /// Active voxels: bit n % 64 of word n / 64 for offset n.
    pub active: [u64; 8],
}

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
    /// A level set `FloatGrid` from leaves of 8³ voxels: `leaves[n]` has its voxel (0, 0, 0) at
    /// index `origin` (a multiple of 8 on each axis, each leaf a different one), the signed distance
    /// (m) of voxel (x, y, z) of the leaf at `values[64 x + 8 y + z]`, and that voxel active where bit
    /// `64 x + 8 y + z` of `active` is set (word n / 64, bit n % 64). Voxels in no leaf take the
    /// background, `half_width_voxels × voxel_size`, signed by `tools::signedFloodFill`, as are the
    /// leaves' inactive voxels.
    pub fn from_leaves(leaves: &[LeafBuffer<'_>], voxel_size: f64, half_width_voxels: f64) -> Result<Self, OpenVdbError> {
        let origins: Vec<[i32; 3]> = leaves.iter().map(|l| l.origin).collect();
        let values: Vec<*const f32> = leaves.iter().map(|l| l.values.as_ptr()).collect();
        let masks: Vec<[u64; 8]> = leaves.iter().map(|l| l.active).collect();
        let mut handle = std::ptr::null_mut();
        call("level set from leaves", |message, length| unsafe {
            ffi::vm_level_set_from_leaves(
                origins.as_ptr().cast(),
                values.as_ptr(),
                masks.as_ptr().cast(),
                leaves.len(),
                voxel_size,
                half_width_voxels,
                &mut handle,
                message,
                length,
            )
        })?;
        let handle = NonNull::new(handle).ok_or(OpenVdbError {
            operation: "level set from leaves",
            status: Status::Other,
            message: "no grid returned".into(),
        })?;
        Ok(Self { handle, voxel_size })
    }

    /// Voxel edge length, m.
    pub fn voxel_size(&self) -> f64 {
        self.voxel_size
    }

    /// Runs `iterations` passes of `operation` with a kernel of `width` voxels, then moves the
    /// surface inward by `erosion` (m; negative: outward): a shift of the signed distance the passes
    /// leave, exact while it is one, then `LevelSetTracker::track` (dilate by a voxel, renormalise,
    /// trim) once per voxel moved, which restores the band on the side the surface moved away from.
    pub fn filter(&mut self, operation: FilterOperation, width: u32, iterations: u32, erosion: f64) -> Result<(), OpenVdbError> {
        let width = c_int::try_from(width.max(1)).unwrap_or(c_int::MAX);
        let iterations = c_int::try_from(iterations).unwrap_or(c_int::MAX);
        call("LevelSetFilter", |message, length| unsafe {
            ffi::vm_level_set_filter(self.handle.as_ptr(), operation.code(), width, iterations, erosion, message, length)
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

    /// Origins (index coordinates of voxel (0, 0, 0), multiples of 8) of the surface's leaves of 8³
    /// voxels, in the tree's order.
    pub fn leaf_origins(&self) -> Result<Vec<[i32; 3]>, OpenVdbError> {
        let mut origins = vec![[0i32; 3]; unsafe { ffi::vm_level_set_leaf_count(self.handle.as_ptr()) }];
        call("leaf origins", |message, length| unsafe {
            ffi::vm_level_set_leaf_origins(self.handle.as_ptr(), origins.as_mut_ptr().cast(), origins.len(), message, length)
        })?;
        Ok(origins)
    }

    /// φ ← max(φ, bound) on the leaves at `origins` (leaves of this level set, from
    /// [`LevelSet::leaf_origins`]), with `bounds[n]` the bounds (m) of leaf `origins[n]` in the order of
    /// [`LeafBuffer::values`] (−∞: none). A voxel left within the band is active; one raised to the
    /// band's edge or beyond takes the background and is inactive.
    pub fn raise(&mut self, origins: &[[i32; 3]], bounds: &[[f32; 512]]) -> Result<(), OpenVdbError> {
        if origins.len() != bounds.len() {
            return Err(OpenVdbError { operation: "raise", status: Status::InvalidArgument, message: "one bound array per leaf origin".into() });
        }
        let count = origins.len();
        call("raise", |message, length| unsafe {
            ffi::vm_level_set_raise(self.handle.as_ptr(), origins.as_ptr().cast(), bounds.as_ptr().cast(), count, message, length)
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

    /// A leaf's origin, values and active mask, owned.
    type OwnedLeaf = ([i32; 3], Box<[f32; 512]>, [u64; 8]);

    /// The plane z = `height` (m) as a signed distance on the leaves of a 2 × 2 × 2 block of
    /// leaves at the origin, active within `band` (m) of the plane.
    fn plane_leaves(voxel: f64, height: f64, band: f64) -> Vec<OwnedLeaf> {
        let mut leaves = Vec::new();
        for lx in 0..2 {
            for ly in 0..2 {
                for lz in 0..2 {
                    let origin = [8 * lx, 8 * ly, 8 * lz];
                    let mut values = Box::new([0.0f32; 512]);
                    let mut active = [0u64; 8];
                    for n in 0..512usize {
                        let z = f64::from(origin[2] + (n & 7) as i32) * voxel;
                        let phi = z - height;
                        values[n] = phi.clamp(-band, band) as f32;
                        if phi.abs() < band {
                            active[n / 64] |= 1 << (n % 64);
                        }
                    }
                    leaves.push((origin, values, active));
                }
            }
        }
        leaves
    }

    fn buffers(leaves: &[OwnedLeaf]) -> Vec<LeafBuffer<'_>> {
        leaves.iter().map(|(origin, values, active)| LeafBuffer { origin: *origin, values, active: *active }).collect()
    }

    #[test]
    fn leaves_become_the_grid_and_the_inside_is_negative() {
        let voxel = 0.01;
        let leaves = plane_leaves(voxel, 0.075, 0.03);
        let level_set = LevelSet::from_leaves(&buffers(&leaves), voxel, 3.0).unwrap();
        // Voxels with |z − 7.5 voxels| < 3: z = 5 … 10, six layers of 16 × 16.
        assert_eq!(level_set.active_voxel_count(), 6 * 16 * 16);
        let phi = level_set.sample(&[[0.05, 0.05, 0.08], [0.05, 0.05, 0.0], [0.05, 0.05, 0.15], [0.5, 0.5, -1.0]]).unwrap();
        assert!((phi[0] - 0.005).abs() < 1e-6, "{phi:?}");
        // Below the band the leaves' inactive values are −background; above, +background.
        assert!((phi[1] + 0.03).abs() < 1e-6 && (phi[2] - 0.03).abs() < 1e-6, "{phi:?}");
        // Far from every leaf: the background, positive (nothing encloses it).
        assert!((phi[3] - 0.03).abs() < 1e-6, "{phi:?}");
    }

    #[test]
    fn bad_leaves_and_unwritable_paths_are_errors() {
        let voxel = 0.01;
        let leaves = plane_leaves(voxel, 0.075, 0.03);
        let mut bad = buffers(&leaves);
        bad[1].origin = [3, 0, 0];
        let err = LevelSet::from_leaves(&bad, voxel, 3.0).err().unwrap();
        assert_eq!(err.status, Status::InvalidArgument);
        let mut twice = buffers(&leaves);
        twice[1].origin = twice[0].origin;
        assert_eq!(LevelSet::from_leaves(&twice, voxel, 3.0).err().unwrap().status, Status::InvalidArgument);
        assert_eq!(LevelSet::from_leaves(&buffers(&leaves), 0.0, 3.0).err().unwrap().status, Status::InvalidArgument);
        let mut level_set = LevelSet::from_leaves(&buffers(&leaves), voxel, 3.0).unwrap();
        let err = level_set.set_temperature(&[1.0], 20.0).unwrap_err();
        assert_eq!(err.status, Status::InvalidArgument);
        let err = level_set.write(Path::new("/nonexistent-dir/x.vdb")).unwrap_err();
        assert_eq!(err.status, Status::Io, "{err}");
        assert!(err.message.contains("nonexistent-dir"), "{err}");
    }
}
