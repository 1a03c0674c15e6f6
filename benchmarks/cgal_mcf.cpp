// CGAL mean-curvature-flow skeleton (Tagliasacchi et al. 2012) as a peer for the benchmarks.
//
// Usage: cgal_mcf INPUT.off OUTPUT.txt
//
// Reads a triangle mesh in OFF format, runs CGAL::extract_mean_curvature_flow_skeleton with its
// default parameters and writes
//
//   K E
//   x y z              (K lines: node positions)
//   i j                (E lines: edges, 0-based node indices)
//   n v_1 ... v_n      (K lines: the input vertices, 0-based, collapsed into each node)
//
// Input vertex indices are those of the OFF file. The wall time of the extraction alone (no
// file I/O) goes to stdout as "seconds=...". CGAL accepts only closed, single-component
// triangle meshes; anything else exits with status 2 and a message on stderr.
//
// Build (see benchmarks/peers.py):
//   g++ -O2 -DNDEBUG -DCGAL_EIGEN3_ENABLED $(pkg-config --cflags eigen3) cgal_mcf.cpp \
//       -o cgal_mcf -lgmp -lmpfr

#include <CGAL/Polygon_mesh_processing/connected_components.h>
#include <CGAL/Simple_cartesian.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/extract_mean_curvature_flow_skeleton.h>
#include <CGAL/IO/OFF.h>
#include <boost/graph/graph_traits.hpp>

#include <array>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <string>
#include <vector>

typedef CGAL::Simple_cartesian<double> Kernel;
typedef Kernel::Point_3 Point;
typedef CGAL::Surface_mesh<Point> Mesh;
typedef boost::graph_traits<Mesh>::vertex_descriptor vertex_descriptor;
typedef boost::graph_traits<Mesh>::face_descriptor face_descriptor;
typedef CGAL::Mean_curvature_flow_skeletonization<Mesh> Skeletonization;
typedef Skeletonization::Skeleton Skeleton;
typedef boost::graph_traits<Skeleton>::vertex_descriptor skeleton_vertex;
typedef boost::graph_traits<Skeleton>::edge_descriptor skeleton_edge;

static int fail(const std::string& message) {
  std::cerr << "cgal_mcf: " << message << std::endl;
  return 2;
}

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: cgal_mcf INPUT.off OUTPUT.txt" << std::endl;
    return 1;
  }

  std::vector<Point> points;
  std::vector<std::vector<std::size_t>> polygons;
  if (!CGAL::IO::read_OFF(std::string(argv[1]), points, polygons) || points.empty()) {
    return fail(std::string("cannot read an OFF mesh from ") + argv[1] + ".");
  }

  // Build the mesh vertex by vertex so that vertex i of the mesh is vertex i of the file.
  Mesh mesh;
  for (const Point& p : points) mesh.add_vertex(p);
  for (std::size_t i = 0; i < polygons.size(); ++i) {
    const std::vector<std::size_t>& poly = polygons[i];
    if (poly.size() != 3) {
      return fail("face " + std::to_string(i) + " has " + std::to_string(poly.size()) +
                  " vertices; CGAL's skeletonization needs a triangle mesh. Triangulate it first.");
    }
    for (std::size_t v : poly) {
      if (v >= points.size()) return fail("face " + std::to_string(i) + " has a bad index.");
    }
    face_descriptor f = mesh.add_face(vertex_descriptor(static_cast<Mesh::size_type>(poly[0])),
                                      vertex_descriptor(static_cast<Mesh::size_type>(poly[1])),
                                      vertex_descriptor(static_cast<Mesh::size_type>(poly[2])));
    if (f == Mesh::null_face()) {
      return fail("face " + std::to_string(i) +
                  " makes the mesh non-manifold or inconsistently oriented; CGAL needs an "
                  "oriented 2-manifold. Repair the mesh first.");
    }
  }
  for (vertex_descriptor v : mesh.vertices()) {
    if (mesh.is_isolated(v)) {
      return fail("vertex " + std::to_string(static_cast<std::size_t>(v)) +
                  " belongs to no face; remove unused vertices first.");
    }
  }
  if (!CGAL::is_closed(mesh)) {
    return fail("the mesh has boundary edges; CGAL's skeletonization needs a closed mesh.");
  }
  Mesh::Property_map<face_descriptor, std::size_t> component =
      mesh.add_property_map<face_descriptor, std::size_t>("f:component", 0).first;
  std::size_t n_components = CGAL::Polygon_mesh_processing::connected_components(mesh, component);
  if (n_components != 1) {
    return fail("the mesh has " + std::to_string(n_components) +
                " connected components; CGAL's skeletonization needs exactly one.");
  }

  Skeleton skeleton;
  auto start = std::chrono::steady_clock::now();
  CGAL::extract_mean_curvature_flow_skeleton(mesh, skeleton);
  auto stop = std::chrono::steady_clock::now();
  double seconds = std::chrono::duration<double>(stop - start).count();

  std::ofstream out(argv[2]);
  if (!out) return fail(std::string("cannot write ") + argv[2] + ".");
  out << std::setprecision(17);
  out << boost::num_vertices(skeleton) << " " << boost::num_edges(skeleton) << "\n";
  for (skeleton_vertex v : CGAL::make_range(boost::vertices(skeleton))) {
    const Point& p = skeleton[v].point;
    out << p.x() << " " << p.y() << " " << p.z() << "\n";
  }
  for (skeleton_edge e : CGAL::make_range(boost::edges(skeleton))) {
    out << boost::source(e, skeleton) << " " << boost::target(e, skeleton) << "\n";
  }
  for (skeleton_vertex v : CGAL::make_range(boost::vertices(skeleton))) {
    const std::vector<vertex_descriptor>& members = skeleton[v].vertices;
    out << members.size();
    for (vertex_descriptor m : members) out << " " << static_cast<std::size_t>(m);
    out << "\n";
  }
  if (!out) return fail(std::string("writing ") + argv[2] + " failed.");
  std::cout << "seconds=" << std::setprecision(6) << seconds << std::endl;
  return 0;
}
