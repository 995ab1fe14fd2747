// The level-set filter's hot loops over the narrow band, leaf by leaf: LevelSetFilter's box passes
// and LevelSetTracker's renormalisation (THIRD_BIAS, TVD_RK1) with OpenVDB's arithmetic (its Godunov
// norm and its order of operations; its third-order differences with the two divisions as products,
// see `ahead`), so the box passes are bit for bit OpenVDB's and the renormalised band within a few
// float ulps of it. What differs is the access: OpenVDB reads each voxel's nineteen-point
// stencil through a ValueAccessor, one tree lookup per point; here each leaf looks up its face
// neighbours once and copies their nearest layers beside its own values (the stencils are
// axis-aligned and reach three voxels, less than a leaf).
#pragma once

#include <algorithm>
#include <initializer_list>

#include <openvdb/openvdb.h>
#include <openvdb/math/FiniteDifference.h>
#include <openvdb/tools/LevelSetTracker.h>
#include <openvdb/tools/Morphology.h>
#include <openvdb/tree/LeafManager.h>

namespace band {

using Tree = openvdb::FloatTree;
using Leaf = Tree::LeafNodeType;
using Leaves = openvdb::tree::LeafManager<Tree>;
constexpr int DIM = 8;

// How far the stencils reach from a voxel along an axis: the third-order differences' three.
constexpr int REACH = 3;
constexpr int PADDED = DIM + 2 * REACH;

// A leaf's values and, `depth` voxels deep, its face neighbours' along the axes in `axes` (or
// their tiles' values where a neighbour has no leaf), copied into one padded block: every value an
// axis-aligned stencil of reach `depth` reads, each then one load. The rest of the block stays
// unset: no stencil reads it.
struct Cross {
    float block[PADDED * PADDED * PADDED];

    static int index(int x, int y, int z) { return ((x + REACH) * PADDED + (y + REACH)) * PADDED + (z + REACH); }

    Cross(const Tree& tree, const Leaf& leaf, std::initializer_list<int> axes, int depth) {
        const float* centre = leaf.buffer().data();
        for (int x = 0; x < DIM; ++x)
            for (int y = 0; y < DIM; ++y) std::copy_n(centre + ((x << 6) | (y << 3)), DIM, block + index(x, y, 0));
        const openvdb::Coord o = leaf.origin();
        for (int axis : axes) {
            for (int side = -1; side <= 1; side += 2) {
                openvdb::Coord step(0, 0, 0);
                step[axis] = side * DIM;
                const Leaf* neighbour = tree.probeConstLeaf(o + step);
                const float* values = neighbour ? neighbour->buffer().data() : nullptr;
                const float tile = neighbour ? 0.0f : tree.getValue(o + step);
                for (int d = 0; d < depth; ++d) {
                    // Layer `local` of the block (outside the leaf) is layer `inside` of the neighbour.
                    const int local = side < 0 ? -1 - d : DIM + d;
                    const int inside = side < 0 ? DIM - 1 - d : d;
                    for (int a = 0; a < DIM; ++a) {
                        if (axis == 2) {
                            for (int b = 0; b < DIM; ++b)
                                block[index(a, b, local)] = values ? values[(a << 6) | (b << 3) | inside] : tile;
                            continue;
                        }
                        // Along x or y a row of z is contiguous in both.
                        float* row = block + (axis == 0 ? index(local, a, 0) : index(a, local, 0));
                        if (values) std::copy_n(values + (axis == 0 ? (inside << 6) | (a << 3) : (a << 6) | (inside << 3)), DIM, row);
                        else std::fill_n(row, DIM, tile);
                    }
                }
            }
        }
    }

    // The value at leaf-local (x, y, z), at most one of them outside [0, DIM), by at most the depth.
    float at(int x, int y, int z) const { return block[index(x, y, z)]; }
};

inline void coords(openvdb::Index n, int& x, int& y, int& z) {
    x = int(n >> 6); y = int((n >> 3) & 7); z = int(n & 7);
}

// One box pass of half width `width` along `axis` over the active voxels (LevelSetFilter's Avg).
inline void box_pass(Tree& tree, Leaves& leaves, int axis, int width) {
    const float fraction = 1.0f / float(2 * width + 1);
    leaves.foreach([&](Leaf& leaf, size_t index) {
        const Cross cross(tree, leaf, {axis}, width);
        float* out = leaves.getBuffer(index, 1).data();
        for (auto it = leaf.cbeginValueOn(); it; ++it) {
            int c[3];
            coords(it.pos(), c[0], c[1], c[2]);
            float sum = 0.0f;
            const int centre = c[axis];
            for (c[axis] = centre - width; c[axis] <= centre + width; ++c[axis]) sum += cross.at(c[0], c[1], c[2]);
            out[it.pos()] = sum * fraction;
        }
    });
    leaves.swapLeafBuffer(1);
}

// OpenVDB's third-order one-sided differences (D1<FD_3RD>, D1<BD_3RD>: p3/3 − 1.5 p2 + 3 p1 − 11 p0/6,
// in double, rounded to float) with the two divisions as products with the reciprocals: twelve
// divisions per voxel and renormalisation step, each several times a product's cost (the filter's
// CPU time 10 % lower, interleaved runs of `bench --only levelset_100k`). Each difference is within
// a double ulp or two of OpenVDB's; through the renormalisation steps the band moves off OpenVDB's
// by float round-off: over tests/data/vdb_melt.toml's 8 frames (5 mm voxels) 21 % of the active
// voxels differ, by at most 2.8e-9 m (6e-7 of a voxel).
inline float ahead(float p3, float p2, float p1, float p0) {
    return static_cast<float>(p3 * (1.0 / 3.0) - 1.5 * p2 + 3.0 * p1 - p0 * (11.0 / 6.0));
}

inline float behind(float m3, float m2, float m1, float m0) { return -ahead(m3, m2, m1, m0); }

// `count` Euler steps of the reinitialisation equation (LevelSetTracker's Normalizer, THIRD_BIAS,
// TVD_RK1: dt = 0.3 voxel).
inline void normalize(Tree& tree, Leaves& leaves, float voxel, int count) {
    const float dt = voxel * 0.3f, inverse = 1.0f / voxel;
    leaves.rebuildAuxBuffers(1);
    for (int pass = 0; pass < count; ++pass) {
        leaves.foreach([&](Leaf& leaf, size_t index) {
            const Cross s(tree, leaf, {0, 1, 2}, REACH);
            float* out = leaves.getBuffer(index, 1).data();
            for (auto it = leaf.cbeginValueOn(); it; ++it) {
                int x, y, z;
                coords(it.pos(), x, y, z);
                const float phi0 = s.at(x, y, z);
                const openvdb::Vec3f up(ahead(s.at(x + 3, y, z), s.at(x + 2, y, z), s.at(x + 1, y, z), phi0),
                                        ahead(s.at(x, y + 3, z), s.at(x, y + 2, z), s.at(x, y + 1, z), phi0),
                                        ahead(s.at(x, y, z + 3), s.at(x, y, z + 2), s.at(x, y, z + 1), phi0));
                const openvdb::Vec3f down(behind(s.at(x - 3, y, z), s.at(x - 2, y, z), s.at(x - 1, y, z), phi0),
                                          behind(s.at(x, y - 3, z), s.at(x, y - 2, z), s.at(x, y - 1, z), phi0),
                                          behind(s.at(x, y, z - 3), s.at(x, y, z - 2), s.at(x, y, z - 1), phi0));
                const float norm = openvdb::math::GodunovsNormSqrd(phi0 > 0, down, up);
                float v = phi0 / (openvdb::math::Sqrt(openvdb::math::Pow2(phi0) + norm) + openvdb::math::Tolerance<float>::value());
                v = phi0 - dt * v * (openvdb::math::Sqrt(norm) * inverse - 1.0f);
                out[it.pos()] = v;
            }
        });
        leaves.swapLeafBuffer(1);
    }
    leaves.removeAuxBuffers();
}

// LevelSetTracker::track with the normalisation above: dilate the band by a voxel, renormalise
// (three steps, the tracker's default), trim and prune.
// A tracker set to another scheme than the one normalize() implements tracks with OpenVDB's own.
inline void track(openvdb::tools::LevelSetTracker<openvdb::FloatGrid>& tracker, openvdb::FloatGrid& grid) {
    if (tracker.getSpatialScheme() != openvdb::math::THIRD_BIAS || tracker.getTemporalScheme() != openvdb::math::TVD_RK1) {
        tracker.track();
        return;
    }
    openvdb::tools::dilateActiveValues(tracker.leafs(), 1, openvdb::tools::NN_FACE, openvdb::tools::IGNORE_TILES);
    normalize(grid.tree(), tracker.leafs(), float(grid.voxelSize()[0]), tracker.getNormCount());
    tracker.prune();
}

// LevelSetFilter::box(width): a box pass along each axis (x, z, y, as OpenVDB orders them), then a
// track. LevelSetFilter::mean is one of these, gaussian four.
inline void box(openvdb::tools::LevelSetTracker<openvdb::FloatGrid>& tracker, openvdb::FloatGrid& grid, int width) {
    tracker.leafs().rebuildAuxBuffers(1);
    width = std::max(1, width);
    for (int axis : {0, 2, 1}) box_pass(grid.tree(), tracker.leafs(), axis, width);
    track(tracker, grid);
}

inline void gaussian(openvdb::tools::LevelSetTracker<openvdb::FloatGrid>& tracker, openvdb::FloatGrid& grid, int width) {
    for (int n = 0; n < 4; ++n) box(tracker, grid, width);
}

}  // namespace band
