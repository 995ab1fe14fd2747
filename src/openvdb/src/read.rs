//! Reading a level set back from a `.vdb` file as its zero-isosurface mesh (`cpp/read.cpp`).

use std::ffi::CString;
use std::path::Path;
use std::ptr::NonNull;

use super::{OpenVdbError, Status, SurfaceMesh, call};

mod ffi {
    #[repr(C)]
    pub struct vm_file_mesh {
        _private: [u8; 0],
    }

    unsafe extern "C" {
        pub fn vm_read_level_set_mesh(
            path: *const std::ffi::c_char,
            grid: *const std::ffi::c_char,
            adaptivity: f64,
            out: *mut *mut vm_file_mesh,
            message: *mut std::ffi::c_char,
            message_length: usize,
        ) -> i32;
        pub fn vm_file_mesh_sizes(mesh: *const vm_file_mesh, points: *mut usize, triangles: *mut usize, quads: *mut usize);
        pub fn vm_file_mesh_copy(mesh: *const vm_file_mesh, points: *mut f32, triangles: *mut u32, quads: *mut u32);
        pub fn vm_file_mesh_free(mesh: *mut vm_file_mesh);
    }
}

/// Reads the level-set grid `grid` of the `.vdb` file at `path` and meshes its zero isosurface
/// (`volumeToMesh`, `adaptivity` in [0, 1]); faces wind as [`super::LevelSet::to_mesh`]'s do.
pub fn read_level_set_mesh(path: &Path, grid: &str, adaptivity: f64) -> Result<SurfaceMesh, OpenVdbError> {
    let invalid = |what: String| OpenVdbError { operation: "read", status: Status::InvalidArgument, message: what };
    let c_path = CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| invalid(format!("{} contains a NUL byte", path.display())))?;
    let c_grid = CString::new(grid).map_err(|_| invalid(format!("grid name {grid:?} contains a NUL byte")))?;
    let mut handle = std::ptr::null_mut();
    call("read", |message, length| unsafe { ffi::vm_read_level_set_mesh(c_path.as_ptr(), c_grid.as_ptr(), adaptivity, &mut handle, message, length) })?;
    let handle = NonNull::new(handle).ok_or_else(|| OpenVdbError { operation: "read", status: Status::Other, message: "no mesh returned".into() })?;
    let (mut points, mut triangles, mut quads) = (0usize, 0usize, 0usize);
    unsafe {
        ffi::vm_file_mesh_sizes(handle.as_ptr(), &mut points, &mut triangles, &mut quads);
        let mut mesh = SurfaceMesh { points: vec![[0.0; 3]; points], triangles: vec![[0; 3]; triangles], quads: vec![[0; 4]; quads] };
        ffi::vm_file_mesh_copy(handle.as_ptr(), mesh.points.as_mut_ptr().cast(), mesh.triangles.as_mut_ptr().cast(), mesh.quads.as_mut_ptr().cast());
        ffi::vm_file_mesh_free(handle.as_ptr());
        Ok(mesh)
    }
}
