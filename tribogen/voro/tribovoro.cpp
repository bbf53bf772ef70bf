// tribovoro: Voronoi cells of selected seeds with voro++ (Debian's voro++-dev), for
// tribogen.tessellation's "voro++" backend. Built by tribogen/voro/__init__.py (scripts/setup.sh).
//
// stdin, little-endian binary: int64 n, int64 m, float64 merge, n x 3 float64 points, m int64
// candidate indices. Coordinates should be in units of the grain size: voro++'s plane tolerance
// is absolute (1e-11).
// stdout: int64 n_vertex, n_face, n_face_vertex, n_region_vertex; float64 n_vertex x 3
// vertices; int32 cell_faces (m,), face_order (n_face,), face_vertex (n_face_vertex,),
// cell_order (m,), region_vertex (n_region_vertex,).
// Each candidate's faces in voro++'s order (each polygon ordered, merged vertices met twice in a
// row once) and its distinct vertex ids (its region). Vertices of all cells are merged when
// equal to `merge` (the same grid cell of size `merge`, or a neighbouring one within merge/1000:
// two cells' copies of one vertex differ by rounding only). A cell touching the container (a
// box 1 unit beyond the points) is unbounded or needs seeds that are not there: its region
// starts with -1, scipy's vertex at infinity.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <unordered_map>
#include <vector>
#include <algorithm>

#include <voro++/voro++.hh>

struct Key {
    int64_t i, j, k;
    bool operator==(const Key &o) const { return i == o.i && j == o.j && k == o.k; }
};
struct KeyHash {
    size_t operator()(const Key &a) const {
        uint64_t h = (uint64_t)a.i * 0x9E3779B97F4A7C15ULL;
        h ^= (uint64_t)a.j * 0xC2B2AE3D27D4EB4FULL + (h << 6) + (h >> 2);
        h ^= (uint64_t)a.k * 0x165667B19E3779F9ULL + (h << 6) + (h >> 2);
        return (size_t)h;
    }
};

static void read_all(void *buf, size_t size) {
    if (size && fread(buf, 1, size, stdin) != size) { fprintf(stderr, "tribovoro: short input\n"); exit(2); }
}
template <class T> static void write_vec(const std::vector<T> &v) {
    if (!v.empty() && fwrite(v.data(), sizeof(T), v.size(), stdout) != v.size()) {
        fprintf(stderr, "tribovoro: write failed\n"); exit(3);
    }
}

int main() {
    int64_t n, m;
    double merge;
    read_all(&n, 8); read_all(&m, 8); read_all(&merge, 8);
    if (n < 1 || m < 0 || !(merge > 0)) { fprintf(stderr, "tribovoro: bad header\n"); return 2; }
    std::vector<double> pts(3 * n);
    std::vector<int64_t> cand(m);
    read_all(pts.data(), 24 * n); read_all(cand.data(), 8 * m);

    double lo[3], hi[3];
    for (int a = 0; a < 3; a++) { lo[a] = hi[a] = pts[a]; }
    for (int64_t p = 0; p < n; p++)
        for (int a = 0; a < 3; a++) { lo[a] = std::min(lo[a], pts[3 * p + a]); hi[a] = std::max(hi[a], pts[3 * p + a]); }
    for (int a = 0; a < 3; a++) { lo[a] -= 1.0; hi[a] += 1.0; }
    // about five seeds per block (voro++'s advice)
    double vol = (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
    double side = std::cbrt(5.0 * vol / (double)n);
    int nb[3];
    for (int a = 0; a < 3; a++) nb[a] = std::max(1, (int)std::ceil((hi[a] - lo[a]) / side));
    voro::container con(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], nb[0], nb[1], nb[2], false, false, false, 8);
    // a point equal to an earlier one (a seed on a mirror plane and its image) is left out, as
    // Qhull leaves it; a candidate left out so has no cell (region -1)
    std::unordered_map<Key, int, KeyHash> exact;
    exact.reserve((size_t)(2 * n));
    for (int64_t p = 0; p < n; p++) {
        Key key;
        std::memcpy(&key.i, &pts[3 * p], 8); std::memcpy(&key.j, &pts[3 * p + 1], 8); std::memcpy(&key.k, &pts[3 * p + 2], 8);
        if (exact.emplace(key, (int)p).second) con.put((int)p, pts[3 * p], pts[3 * p + 1], pts[3 * p + 2]);
    }

    // where each particle sits in the container
    std::vector<int> where_ijk(n, -1), where_q(n, -1);
    for (int ijk = 0; ijk < con.nxyz; ijk++)
        for (int q = 0; q < con.co[ijk]; q++) { where_ijk[con.id[ijk][q]] = ijk; where_q[con.id[ijk][q]] = q; }

    std::unordered_map<Key, int32_t, KeyHash> index;
    index.reserve((size_t)(8 * m));
    std::vector<double> vertices;
    std::vector<int32_t> cell_faces(m, 0), face_order, face_vertex, cell_order(m, 0), region_vertex;
    std::vector<double> cv;
    std::vector<int> fv;
    std::vector<int32_t> gid, reg;
    const double slack = 1e-3;   // of a grid cell
    const double wall_tol = 1e-9;
    voro::voronoicell c;
    for (int64_t s = 0; s < m; s++) {
        int64_t p = cand[s];
        if (p < 0 || p >= n) { fprintf(stderr, "tribovoro: candidate out of range\n"); return 2; }
        if (where_ijk[p] < 0 || !con.compute_cell(c, where_ijk[p], where_q[p])) {
            region_vertex.push_back(-1);
            cell_order[s] = 1;
            continue;
        }
        bool on_wall = false;
        double *pp = con.p[where_ijk[p]] + 3 * where_q[p];
        c.vertices(pp[0], pp[1], pp[2], cv);
        int nv = (int)cv.size() / 3;
        gid.resize(nv);
        for (int v = 0; v < nv; v++) {
            double *x = &cv[3 * v];
            for (int a = 0; a < 3; a++)
                if (x[a] <= lo[a] + wall_tol || x[a] >= hi[a] - wall_tol) on_wall = true;
            double f[3];
            int64_t k[3];
            int alt[3];
            for (int a = 0; a < 3; a++) {
                f[a] = x[a] / merge;
                k[a] = (int64_t)std::floor(f[a]);
                double r = f[a] - (double)k[a];
                alt[a] = r < slack ? -1 : (r > 1.0 - slack ? 1 : 0);
            }
            int32_t found = -1;
            for (int t = 0; t < 8 && found < 0; t++) {
                Key key{k[0], k[1], k[2]};
                bool ok = true;
                for (int a = 0; a < 3; a++)
                    if (t >> a & 1) { if (alt[a] == 0) { ok = false; break; } (&key.i)[a] += alt[a]; }
                if (!ok) continue;
                auto it = index.find(key);
                if (it != index.end()) found = it->second;
            }
            if (found < 0) {
                found = (int32_t)(vertices.size() / 3);
                index.emplace(Key{k[0], k[1], k[2]}, found);
                vertices.insert(vertices.end(), x, x + 3);
            }
            gid[v] = found;
        }
        c.face_vertices(fv);
        size_t i = 0;
        int nf = 0;
        while (i < fv.size()) {
            int order = fv[i++];
            int kept = 0;
            for (int j = 0; j < order; j++) {
                int32_t g = gid[fv[i + j]];
                // merged vertices: drop repeats of the previous one (and of the first at the end)
                if (kept > 0 && face_vertex.back() == g) continue;
                face_vertex.push_back(g);
                kept++;
            }
            if (kept > 1 && face_vertex.back() == face_vertex[face_vertex.size() - kept]) { face_vertex.pop_back(); kept--; }
            i += order;
            face_order.push_back(kept);
            nf++;
        }
        cell_faces[s] = nf;
        reg.assign(gid.begin(), gid.end());
        if (on_wall) reg.push_back(-1);
        std::sort(reg.begin(), reg.end());
        reg.erase(std::unique(reg.begin(), reg.end()), reg.end());
        cell_order[s] = (int32_t)reg.size();
        region_vertex.insert(region_vertex.end(), reg.begin(), reg.end());
    }
    int64_t head[4] = {(int64_t)(vertices.size() / 3), (int64_t)face_order.size(), (int64_t)face_vertex.size(),
                       (int64_t)region_vertex.size()};
    fwrite(head, 8, 4, stdout);
    write_vec(vertices); write_vec(cell_faces); write_vec(face_order); write_vec(face_vertex);
    write_vec(cell_order); write_vec(region_vertex);
    return fflush(stdout) == 0 ? 0 : 3;
}
