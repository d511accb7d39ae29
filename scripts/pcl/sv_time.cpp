// PCL 1.13 SupervoxelClustering timed on one cloud, for scripts/bench_segmentation.py --pcl-bin: the speed
// goal's baseline measured in the same run. PCL is not a dependency of lt-warehouse; this is an optional
// comparison.
//
// Build (Debian: apt-get install libpcl-dev):
//   g++ -O2 -std=c++17 sv_time.cpp -o sv_time -I/usr/include/pcl-1.13 -I/usr/include/eigen3 \
//     -lpcl_segmentation -lpcl_io -lpcl_common -lpcl_octree -lpcl_kdtree -lpcl_search -lpcl_features -lpcl_filters
// Run: sv_time in.pcd seed_resolution repeats
// Prints one line per repeat: the wall time of construction + setInputCloud + extract in ms, then the number
// of supervoxels. Parameters: voxel 0.015 m, colour 0.2, spatial 0.4, normal 1.0, no single-camera transform
// (the thesis's values, thesis_supervoxels.h).
#include <chrono>
#include <iostream>

#include "thesis_supervoxels.h"

int main(int argc, char** argv) {
  if (argc != 4) {
    std::cerr << "usage: sv_time in.pcd seed_resolution repeats\n";
    return 2;
  }
  const pcl::PointCloud<PointT>::Ptr cloud = load_cloud(argv[1]);
  const float seed = std::stof(argv[2]);
  const int repeats = std::stoi(argv[3]);
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    pcl::SupervoxelClustering<PointT> sv(kThesisVoxelResolution, seed);
    SupervoxelMap clusters;
    extract_thesis_supervoxels(sv, cloud, clusters);
    const auto t1 = std::chrono::steady_clock::now();
    std::cout << std::chrono::duration<double, std::milli>(t1 - t0).count() << " " << clusters.size() << std::endl;
  }
  return 0;
}
