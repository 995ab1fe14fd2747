// C ABI for reading a level set back from a .vdb file and meshing it (volumeToMesh), for
// viscomelt's preview renderer. Separate from shim.cpp, which builds level sets; the status codes
// are the same (`Status` in src/lib.rs). No exception crosses the boundary.

#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/tools/VolumeToMesh.h>

#include <cstring>
#include <exception>
#include <mutex>
#include <string>
#include <vector>

namespace {

constexpr int VM_OK = 0;
constexpr int VM_INVALID_ARGUMENT = 1;
constexpr int VM_OPENVDB_ERROR = 2;
constexpr int VM_IO_ERROR = 3;
constexpr int VM_OTHER_ERROR = 4;

void put_message(char* buffer, size_t length, const std::string& message) {
    if (buffer == nullptr || length == 0) return;
    const size_t n = message.size() < length - 1 ? message.size() : length - 1;
    std::memcpy(buffer, message.data(), n);
    buffer[n] = '\0';
}

}  // namespace

struct vm_file_mesh {
    std::vector<openvdb::Vec3s> points;
    std::vector<openvdb::Vec3I> triangles;
    std::vector<openvdb::Vec4I> quads;
};

extern "C" {

// Opens `path`, reads the float grid `grid` (which must be a level set), and meshes its zero
// isosurface.
int vm_read_level_set_mesh(const char* path, const char* grid, double adaptivity, vm_file_mesh** out, char* message,
                           size_t message_length) {
    try {
        if (path == nullptr || grid == nullptr || out == nullptr || !(adaptivity >= 0.0 && adaptivity <= 1.0)) {
            put_message(message, message_length, "invalid argument to vm_read_level_set_mesh");
            return VM_INVALID_ARGUMENT;
        }
        static std::once_flag flag;
        std::call_once(flag, [] { openvdb::initialize(); });
        openvdb::io::File file(path);
        file.open();
        openvdb::GridBase::Ptr base = file.readGrid(grid);
        file.close();
        auto surface = openvdb::gridPtrCast<openvdb::FloatGrid>(base);
        if (!surface || surface->getGridClass() != openvdb::GRID_LEVEL_SET) {
            put_message(message, message_length, std::string("grid ") + grid + " is not a float level set");
            return VM_INVALID_ARGUMENT;
        }
        auto mesh = new vm_file_mesh();
        openvdb::tools::volumeToMesh(*surface, mesh->points, mesh->triangles, mesh->quads, 0.0, adaptivity);
        *out = mesh;
        return VM_OK;
    } catch (const openvdb::IoError& e) {
        put_message(message, message_length, e.what());
        return VM_IO_ERROR;
    } catch (const openvdb::Exception& e) {
        put_message(message, message_length, e.what());
        return VM_OPENVDB_ERROR;
    } catch (const std::exception& e) {
        put_message(message, message_length, e.what());
        return VM_OTHER_ERROR;
    } catch (...) {
        put_message(message, message_length, "unknown C++ exception");
        return VM_OTHER_ERROR;
    }
}

void vm_file_mesh_sizes(const vm_file_mesh* mesh, size_t* points, size_t* triangles, size_t* quads) {
    *points = mesh->points.size();
    *triangles = mesh->triangles.size();
    *quads = mesh->quads.size();
}

// Copies into caller buffers sized by vm_file_mesh_sizes: xyz per point, 3 and 4 indices per face.
void vm_file_mesh_copy(const vm_file_mesh* mesh, float* points, uint32_t* triangles, uint32_t* quads) {
    if (!mesh->points.empty()) std::memcpy(points, mesh->points.data(), mesh->points.size() * sizeof(openvdb::Vec3s));
    if (!mesh->triangles.empty())
        std::memcpy(triangles, mesh->triangles.data(), mesh->triangles.size() * sizeof(openvdb::Vec3I));
    if (!mesh->quads.empty()) std::memcpy(quads, mesh->quads.data(), mesh->quads.size() * sizeof(openvdb::Vec4I));
}

void vm_file_mesh_free(vm_file_mesh* mesh) { delete mesh; }

}  // extern "C"
