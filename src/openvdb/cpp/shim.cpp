// C ABI over the system OpenVDB for viscomelt: a narrow-band level set from leaf buffers computed
// by the caller, level-set filtering and erosion, an optional temperature grid on the level set's
// active voxels, blosc-compressed writing and volumeToMesh. Every entry point catches every C++
// exception and reports it as a status code plus a message copied into the caller's buffer; no
// exception crosses the boundary.

#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/LevelSetFilter.h>
#include <openvdb/tools/LevelSetTracker.h>
#include <openvdb/tools/SignedFloodFill.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <openvdb/tree/LeafManager.h>

#include "band.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <fstream>
#include <mutex>
#include <string>
#include <vector>

namespace {

// Status codes; keep in step with `Status` in src/openvdb/src/lib.rs.
constexpr int VM_OK = 0;
constexpr int VM_INVALID_ARGUMENT = 1;
constexpr int VM_OPENVDB_ERROR = 2;
constexpr int VM_IO_ERROR = 3;
constexpr int VM_OTHER_ERROR = 4;

void set_message(char* buffer, size_t length, const std::string& message) {
    if (buffer == nullptr || length == 0) return;
    const size_t n = message.size() < length - 1 ? message.size() : length - 1;
    std::memcpy(buffer, message.data(), n);
    buffer[n] = '\0';
}

template <typename F>
int guarded(char* message, size_t message_length, F&& body) {
    try {
        return body();
    } catch (const openvdb::IoError& e) {
        set_message(message, message_length, e.what());
        return VM_IO_ERROR;
    } catch (const openvdb::Exception& e) {
        set_message(message, message_length, e.what());
        return VM_OPENVDB_ERROR;
    } catch (const std::exception& e) {
        set_message(message, message_length, e.what());
        return VM_OTHER_ERROR;
    } catch (...) {
        set_message(message, message_length, "unknown C++ exception");
        return VM_OTHER_ERROR;
    }
}

void initialize_once() {
    static std::once_flag flag;
    std::call_once(flag, [] { openvdb::initialize(); });
}

}  // namespace

extern "C" {

struct vm_level_set {
    openvdb::FloatGrid::Ptr surface;
    openvdb::FloatGrid::Ptr temperature;
};

struct vm_mesh {
    std::vector<openvdb::Vec3s> points;
    std::vector<openvdb::Vec3I> triangles;
    std::vector<openvdb::Vec4I> quads;
};

// Filter operations; keep in step with `FilterOperation` in lib.rs.
enum { VM_FILTER_MEAN = 0, VM_FILTER_GAUSSIAN = 1, VM_FILTER_MEDIAN = 2, VM_FILTER_MEAN_CURVATURE = 3, VM_FILTER_LAPLACIAN = 4 };

// A level set from `leaf_count` leaves of 8^3 voxels: leaf n has its voxel (0, 0, 0) at index
// `origins[3n..3n+3]`, its 512 values at `values[n][0..512]` (offset 64 x + 8 y + z, OpenVDB's
// order) and its active mask in `masks[8n..8n+8]` (bit b of word w: offset 64 w + b). Voxels
// outside every leaf take the background (half width x voxel); the signed flood fill then makes
// the tiles enclosed by negative values negative.
int vm_level_set_from_leaves(const int32_t* origins, const float* const* values, const uint64_t* masks, size_t leaf_count,
                             double voxel_size, double half_width_voxels, vm_level_set** out, char* message,
                             size_t message_length) {
    return guarded(message, message_length, [&] {
        if (out == nullptr || (leaf_count > 0 && (origins == nullptr || values == nullptr || masks == nullptr)) ||
            !(voxel_size > 0.0) || !(half_width_voxels >= 1.0)) {
            set_message(message, message_length, "invalid argument to vm_level_set_from_leaves");
            return VM_INVALID_ARGUMENT;
        }
        initialize_once();
        using Leaf = openvdb::FloatTree::LeafNodeType;
        static_assert(Leaf::SIZE == 512, "8^3 leaves");
        const float background = static_cast<float>(voxel_size * half_width_voxels);
        auto grid = openvdb::createLevelSet<openvdb::FloatGrid>(voxel_size, half_width_voxels);
        auto& tree = grid->tree();
        for (size_t n = 0; n < leaf_count; ++n) {
            const openvdb::Coord origin(origins[3 * n], origins[3 * n + 1], origins[3 * n + 2]);
            if ((origin.x() & 7) != 0 || (origin.y() & 7) != 0 || (origin.z() & 7) != 0 || tree.probeConstLeaf(origin)) {
                set_message(message, message_length, "leaf origins must be distinct multiples of 8");
                return VM_INVALID_ARGUMENT;
            }
            auto* leaf = new Leaf(origin, background, false);
            std::memcpy(leaf->buffer().data(), values[n], Leaf::SIZE * sizeof(float));
            auto& mask = leaf->getValueMask();
            for (openvdb::Index w = 0; w < 8; ++w) mask.template getWord<uint64_t>(w) = masks[8 * n + w];
            tree.addLeaf(leaf);
        }
        openvdb::tools::signedFloodFill(tree);
        grid->setName("surface");
        grid->setGridClass(openvdb::GRID_LEVEL_SET);
        *out = new vm_level_set{grid, nullptr};
        return VM_OK;
    });
}

void vm_level_set_free(vm_level_set* level_set) { delete level_set; }

namespace {

// Adds `shift` to every active value of `grid` and turns off those that leave the band (|phi| at or
// beyond the background), which become +-background.
void shift_band(openvdb::FloatGrid& grid, float shift) {
    using Leaf = openvdb::FloatTree::LeafNodeType;
    const float width = grid.tree().background();
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(grid.tree());
    leaves.foreach([&](Leaf& leaf, size_t) {
        float* values = leaf.buffer().data();
        auto& mask = leaf.getValueMask();
        for (auto it = mask.beginOn(); it; ++it) {
            const openvdb::Index n = it.pos();
            const float phi = values[n] + shift;
            if (std::abs(phi) < width) {
                values[n] = phi;
            } else {
                values[n] = std::copysign(width, phi);
                mask.setOff(n);
            }
        }
    });
}

}  // namespace

// `iterations` passes of a LevelSetFilter operation, then an erosion: the surface moves inward by
// `erosion` (negative: outward). The erosion is a shift of the signed distance the passes leave,
// exact while it is one, then a track (dilate by a voxel, renormalise, trim) once per voxel moved,
// which restores the band on the side the surface moved away from.
// Every pass and erosion step renormalises the band (LevelSetTracker::normalize, three iterations).
// It uses the third-order upwind gradient, not the default HJ-WENO5: both read the nineteen-point
// stencil, but with WENO5 the renormalisation took 73 % of a frame's instructions (callgrind, 100k
// particles), and THIRD_BIAS halves the tracker's share (19.5e9 against 39.5e9 instructions over the
// bench's three frames). The band stays as close to a distance (tests/vdb.rs, THIRD_BIAS against
// WENO5): the block's |grad phi| mean 0.990 against 0.986, its faces within 0.071 voxel of the box's
// distance against 0.109; the sphere's 0.990 against 0.991, within 0.38 voxel against 0.36. The
// second-order scheme with three iterations costs as much (20.0e9) and reads the faces within 0.151
// voxel; a first-order scheme, or two iterations of any, put the block's |grad phi| outside its test's
// bound or within 1.5 % of it.
// The mean and Gaussian passes and every track run band.h's leaf-local loops, which leave the band
// as LevelSetFilter does (to a few float ulps: band.h's `ahead`) on 2.5 times fewer instructions in all
// (callgrind, `bench --only levelset_100k`: 17.1e9 against 43.5e9; the renormalisation 5.7e9
// against 29.0e9). The median, mean-curvature and Laplacian flows stay OpenVDB's.
int vm_level_set_filter(vm_level_set* level_set, int operation, int width, int iterations, double erosion,
                        char* message, size_t message_length) {
    return guarded(message, message_length, [&] {
        if (level_set == nullptr || iterations < 0 || width < 1 || !std::isfinite(erosion) || operation < 0 ||
            operation > VM_FILTER_LAPLACIAN) {
            set_message(message, message_length, "invalid argument to vm_level_set_filter");
            return VM_INVALID_ARGUMENT;
        }
        auto& grid = *level_set->surface;
        openvdb::tools::LevelSetFilter<openvdb::FloatGrid> filter(grid);
        filter.setSpatialScheme(openvdb::math::THIRD_BIAS);
        for (int i = 0; i < iterations; ++i) {
            switch (operation) {
                // The leaf-local passes read REACH voxels across a leaf face; wider boxes take
                // OpenVDB's own.
                case VM_FILTER_MEAN: width <= band::REACH ? band::box(filter, grid, width) : filter.mean(width); break;
                case VM_FILTER_GAUSSIAN: width <= band::REACH ? band::gaussian(filter, grid, width) : filter.gaussian(width); break;
                case VM_FILTER_MEDIAN: filter.median(width); break;
                case VM_FILTER_MEAN_CURVATURE: filter.meanCurvature(); break;
                case VM_FILTER_LAPLACIAN: filter.laplacian(); break;
            }
        }
        if (erosion != 0.0) {
            shift_band(grid, static_cast<float>(erosion));
            const int tracks = std::max(1, static_cast<int>(std::ceil(std::abs(erosion) / grid.voxelSize()[0])));
            for (int i = 0; i < tracks; ++i) band::track(filter, grid);
        }
        return VM_OK;
    });
}

// Trilinear samples of the surface's signed distance at world points (xyz per point).
int vm_level_set_sample(const vm_level_set* level_set, const double* xyz, size_t count, float* out, char* message,
                        size_t message_length) {
    return guarded(message, message_length, [&] {
        if (level_set == nullptr || ((xyz == nullptr || out == nullptr) && count > 0)) return VM_INVALID_ARGUMENT;
        openvdb::tools::GridSampler<openvdb::FloatGrid::ConstAccessor, openvdb::tools::BoxSampler> sampler(
            level_set->surface->getConstAccessor(), level_set->surface->transform());
        for (size_t n = 0; n < count; ++n) {
            out[n] = sampler.wsSample(openvdb::Vec3R(xyz[3 * n], xyz[3 * n + 1], xyz[3 * n + 2]));
        }
        return VM_OK;
    });
}

size_t vm_level_set_active_voxel_count(const vm_level_set* level_set) {
    return level_set == nullptr ? 0 : static_cast<size_t>(level_set->surface->activeVoxelCount());
}

// Index coordinates (i, j, k) of the active voxels, in the tree's value-on iteration order.
int vm_level_set_active_voxels(const vm_level_set* level_set, int32_t* ijk, size_t capacity, char* message,
                               size_t message_length) {
    return guarded(message, message_length, [&] {
        if (level_set == nullptr || capacity < vm_level_set_active_voxel_count(level_set)) {
            set_message(message, message_length, "active voxel buffer too small");
            return VM_INVALID_ARGUMENT;
        }
        size_t n = 0;
        for (auto it = level_set->surface->tree().cbeginValueOn(); it; ++it) {
            const openvdb::Coord c = it.getCoord();
            ijk[3 * n] = c.x();
            ijk[3 * n + 1] = c.y();
            ijk[3 * n + 2] = c.z();
            ++n;
        }
        return VM_OK;
    });
}

size_t vm_level_set_leaf_count(const vm_level_set* level_set) {
    return level_set == nullptr ? 0 : static_cast<size_t>(level_set->surface->tree().leafCount());
}

// Origins (index coordinates of voxel (0, 0, 0)) of the surface's leaves, in the tree's leaf order.
int vm_level_set_leaf_origins(const vm_level_set* level_set, int32_t* xyz, size_t capacity, char* message,
                              size_t message_length) {
    return guarded(message, message_length, [&] {
        if (level_set == nullptr || capacity < vm_level_set_leaf_count(level_set)) {
            set_message(message, message_length, "leaf origin buffer too small");
            return VM_INVALID_ARGUMENT;
        }
        size_t n = 0;
        for (auto it = level_set->surface->tree().cbeginLeaf(); it; ++it) {
            const openvdb::Coord c = it->origin();
            xyz[3 * n] = c.x();
            xyz[3 * n + 1] = c.y();
            xyz[3 * n + 2] = c.z();
            ++n;
        }
        return VM_OK;
    });
}

// phi <- max(phi, bound) on the leaves at `origins` (existing leaves of the surface), with 512 bounds per
// leaf in OpenVDB's voxel order (-inf: no bound). A voxel whose value ends within the band is active, one
// at or beyond it takes +-background and is inactive.
int vm_level_set_raise(vm_level_set* level_set, const int32_t* origins, const float* bounds, size_t count,
                       char* message, size_t message_length) {
    return guarded(message, message_length, [&] {
        if (level_set == nullptr || (count > 0 && (origins == nullptr || bounds == nullptr))) {
            return VM_INVALID_ARGUMENT;
        }
        using Leaf = openvdb::FloatTree::LeafNodeType;
        auto& tree = level_set->surface->tree();
        const float width = tree.background();
        for (size_t k = 0; k < count; ++k) {
            Leaf* leaf = tree.probeLeaf(openvdb::Coord(origins[3 * k], origins[3 * k + 1], origins[3 * k + 2]));
            if (leaf == nullptr) {
                set_message(message, message_length, "vm_level_set_raise: no leaf at an origin");
                return VM_INVALID_ARGUMENT;
            }
            float* values = leaf->buffer().data();
            auto& mask = leaf->getValueMask();
            const float* bound = bounds + Leaf::SIZE * k;
            for (openvdb::Index n = 0; n < Leaf::SIZE; ++n) {
                if (!(bound[n] > values[n])) continue;
                if (std::abs(bound[n]) < width) {
                    values[n] = bound[n];
                    mask.setOn(n);
                } else {
                    values[n] = std::copysign(width, bound[n]);
                    mask.setOff(n);
                }
            }
        }
        return VM_OK;
    });
}

// Adds a `temperature` grid with the surface's transform and active topology, one value per active
// voxel in the order of vm_level_set_active_voxels.
int vm_level_set_set_temperature(vm_level_set* level_set, const float* values, size_t count, float background,
                                 char* message, size_t message_length) {
    return guarded(message, message_length, [&] {
        if (level_set == nullptr || (values == nullptr && count > 0) ||
            count != vm_level_set_active_voxel_count(level_set)) {
            set_message(message, message_length, "temperature count differs from the active voxel count");
            return VM_INVALID_ARGUMENT;
        }
        auto tree = openvdb::FloatTree::Ptr(
            new openvdb::FloatTree(level_set->surface->tree(), background, openvdb::TopologyCopy()));
        size_t n = 0;
        for (auto it = tree->beginValueOn(); it; ++it) it.setValue(values[n++]);
        auto grid = openvdb::FloatGrid::create(tree);
        grid->setTransform(level_set->surface->transform().copy());
        grid->setName("temperature");
        grid->setGridClass(openvdb::GRID_FOG_VOLUME);
        grid->insertMeta("units", openvdb::StringMetadata("degC"));
        level_set->temperature = grid;
        return VM_OK;
    });
}

// `openvdb::io::File::write` does not look at its stream after writing, so a full disk leaves a short
// file and no error. This is the same write (the archive's header, metadata and grids to a seekable
// file stream) with the stream checked once it is closed.
class CheckedArchive : public openvdb::io::Archive {
public:
    void write_file(const char* path, const openvdb::GridCPtrVec& grids, const openvdb::MetaMap& meta) const {
        std::ofstream stream(path, std::ios_base::out | std::ios_base::binary);
        if (stream.fail()) OPENVDB_THROW(openvdb::IoError, "could not open " << path << " for writing: " << std::strerror(errno));
        openvdb::io::Archive::write(stream, grids, /*seekable=*/true, meta);
        stream.close();
        if (stream.fail()) OPENVDB_THROW(openvdb::IoError, "could not write all of " << path << ": " << std::strerror(errno));
    }
};

// Writes the grids to `path` (blosc compression, full-precision floats); a write that fails part-way
// (a full disk) is an error. The caller makes the write atomic (temporary name, fsync, rename).
int vm_level_set_write(const vm_level_set* level_set, const char* path, char* message, size_t message_length) {
    return guarded(message, message_length, [&] {
        if (level_set == nullptr || path == nullptr) return VM_INVALID_ARGUMENT;
        openvdb::GridCPtrVec grids;
        level_set->surface->setSaveFloatAsHalf(false);
        grids.push_back(level_set->surface);
        if (level_set->temperature) {
            level_set->temperature->setSaveFloatAsHalf(false);
            grids.push_back(level_set->temperature);
        }
        CheckedArchive archive;
        archive.setCompression(openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK);
        openvdb::MetaMap meta;
        meta.insertMeta("creator", openvdb::StringMetadata("viscomelt"));
        archive.write_file(path, grids, meta);
        return VM_OK;
    });
}

int vm_level_set_to_mesh(const vm_level_set* level_set, double adaptivity, vm_mesh** out, char* message,
                         size_t message_length) {
    return guarded(message, message_length, [&] {
        if (level_set == nullptr || out == nullptr || !(adaptivity >= 0.0 && adaptivity <= 1.0)) {
            set_message(message, message_length, "invalid argument to vm_level_set_to_mesh");
            return VM_INVALID_ARGUMENT;
        }
        auto mesh = new vm_mesh();
        openvdb::tools::volumeToMesh(*level_set->surface, mesh->points, mesh->triangles, mesh->quads, 0.0,
                                     adaptivity);
        *out = mesh;
        return VM_OK;
    });
}

void vm_mesh_sizes(const vm_mesh* mesh, size_t* points, size_t* triangles, size_t* quads) {
    *points = mesh->points.size();
    *triangles = mesh->triangles.size();
    *quads = mesh->quads.size();
}

// Copies into caller buffers sized by vm_mesh_sizes: xyz per point, 3 and 4 indices per face.
void vm_mesh_copy(const vm_mesh* mesh, float* points, uint32_t* triangles, uint32_t* quads) {
    static_assert(sizeof(openvdb::Vec3s) == 3 * sizeof(float), "Vec3s layout");
    static_assert(sizeof(openvdb::Vec3I) == 3 * sizeof(uint32_t), "Vec3I layout");
    static_assert(sizeof(openvdb::Vec4I) == 4 * sizeof(uint32_t), "Vec4I layout");
    if (!mesh->points.empty()) std::memcpy(points, mesh->points.data(), mesh->points.size() * sizeof(openvdb::Vec3s));
    if (!mesh->triangles.empty())
        std::memcpy(triangles, mesh->triangles.data(), mesh->triangles.size() * sizeof(openvdb::Vec3I));
    if (!mesh->quads.empty()) std::memcpy(quads, mesh->quads.data(), mesh->quads.size() * sizeof(openvdb::Vec4I));
}

void vm_mesh_free(vm_mesh* mesh) { delete mesh; }

}  // extern "C"
