// PCL 1.13 SupervoxelClustering followed by the merging of the authors' own code (Verdoja, Thomas, Sugimoto
// 2017: github.com/fverdoja/Fast-3D-Pointcloud-Segmentation, the code the thesis ran), as a reference for
// perception.segmentation's merging. Neither PCL nor that code is a dependency of lt-warehouse; this is an
// optional comparison, built against a checkout of the authors' repository.
//
// Build (Debian: apt-get install libpcl-dev libopencv-dev; F3D = a copy of the authors' repository, commit
// 4c50e4e, made to build against PCL >= 1.11, whose pointers are std::shared_ptr, and to include what it uses):
//   sed -i 's/boost::make_shared/std::make_shared/' $F3D/src/clustering.cpp $F3D/src/testing.cpp
//   sed -i '0,/#include "supervoxel_clustering\/clustering.h"/s//#include <pcl\/common\/io.h>\n&/' \
//     $F3D/src/clustering.cpp
//   g++ -O2 -std=c++17 verdoja_merge.cpp $F3D/src/clustering.cpp $F3D/src/clustering_state.cpp \
//     $F3D/src/color_utilities.cpp $F3D/src/testing.cpp -I$F3D/include -o verdoja_merge \
//     -I/usr/include/pcl-1.13 -I/usr/include/eigen3 -I/usr/include/opencv4 -lpcl_segmentation -lpcl_io \
//     -lpcl_common -lpcl_octree -lpcl_kdtree -lpcl_search -lpcl_features -lpcl_filters -lopencv_core \
//     -lopencv_imgproc
// NaN-guard variant (authors_nan_guard* in tests/data/seg_reference_frame.npz): the guard perception's merging has,
// in $F3D/src/clustering.cpp: init_weights inserts a delta into deltas_c / deltas_g only if it is not NaN and a
// weight into w_new only if it is not NaN; merge inserts a recomputed weight into new_map only if it is not NaN.
// (Without it, one NaN normal makes the adaptive lambda NaN and the code merges nothing.)
// Run: verdoja_merge in.pcd out.txt seed_resolution threshold [rgb convexity criterion lambda]
//   criterion: 0 manual lambda, 1 adaptive lambda (default), 2 equalisation; rgb, convexity: 0 or 1.
// Writes one region per input point, one per line (0 = no supervoxel; regions numbered 1.. in the authors'
// order), to out.txt.tmp renamed to out.txt. Supervoxels: voxel 0.015 m, colour 0.2, spatial 0.4, normal 1.0,
// no single-camera transform (the thesis's values, thesis_supervoxels.h).
#include <cstring>
#include <iostream>
#include <tuple>

#include "supervoxel_clustering/clustering.h"
#include "thesis_supervoxels.h"

using Key = std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>;

static std::uint32_t bits(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}

int main(int argc, char** argv) {
  if (argc != 5 && argc != 9) {
    std::cerr << "usage: verdoja_merge in.pcd out.txt seed_resolution threshold [rgb convexity criterion lambda]\n";
    return 2;
  }
  const pcl::PointCloud<PointT>::Ptr cloud = load_cloud(argv[1]);
  const std::string out_path = argv[2];
  const float seed = std::stof(argv[3]);
  const float threshold = std::stof(argv[4]);
  const bool rgb = argc == 9 && std::stoi(argv[5]) != 0;
  const bool convexity = argc == 9 && std::stoi(argv[6]) != 0;
  const int criterion = argc == 9 ? std::stoi(argv[7]) : 1;
  const float lambda = argc == 9 ? std::stof(argv[8]) : 0.5f;

  pcl::SupervoxelClustering<PointT> sv(kThesisVoxelResolution, seed);
  ClusteringT clusters;
  extract_thesis_supervoxels(sv, cloud, clusters);
  AdjacencyMapT adjacency;
  sv.getSupervoxelAdjacency(adjacency);
  const pcl::PointCloud<pcl::PointXYZL>::Ptr sv_labeled = sv.getLabeledCloud();

  // each voxel centroid -> its supervoxel, to find which supervoxels a merged region holds
  std::map<Key, std::uint32_t> voxel_sv;
  for (const auto& [label, s] : clusters)
    for (const auto& p : s->voxels_->points) voxel_sv[Key(bits(p.x), bits(p.y), bits(p.z))] = label;

  Clustering merging(rgb ? RGB_EUCL : LAB_CIEDE00, convexity ? CONVEX_NORMALS_DIFF : NORMALS_DIFF,
                     criterion == 0 ? MANUAL_LAMBDA : (criterion == 2 ? EQUALIZATION : ADAPTIVE_LAMBDA));
  if (criterion == 0) merging.set_lambda(lambda);
  merging.set_initialstate(clusters, adjacency);
  merging.cluster(threshold);
  const ClusteringT regions = merging.get_currentstate().first;

  std::map<std::uint32_t, std::uint32_t> region_of;  // supervoxel label -> region (1..)
  std::uint32_t r = 0;
  for (const auto& [id, s] : regions) {
    ++r;
    for (const auto& p : s->voxels_->points) {
      const auto it = voxel_sv.find(Key(bits(p.x), bits(p.y), bits(p.z)));
      if (it == voxel_sv.end()) throw std::runtime_error("a region's voxel belongs to no supervoxel");
      region_of[it->second] = r;
    }
  }
  std::vector<std::uint32_t> out;
  out.reserve(sv_labeled->size());
  for (const auto& p : sv_labeled->points) out.push_back(p.label == 0 ? 0u : region_of.at(p.label));
  write_lines(out_path, out);
  std::cerr << argv[1] << " seed " << seed << ": " << clusters.size() << " supervoxels, " << regions.size()
            << " regions (lambda " << merging.get_lambda() << ")\n";
  return 0;
}
