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
// (the thesis's values, as lccp_grid.cpp).
#include <pcl/io/pcd_io.h>
#include <pcl/segmentation/supervoxel_clustering.h>

#include <chrono>
#include <cstdint>
#include <iostream>
#include <map>
#include <string>

using PointT = pcl::PointXYZRGBA;

int main(int argc, char** argv) {
  if (argc != 4) {
    std::cerr << "usage: sv_time in.pcd seed_resolution repeats\n";
    return 2;
  }
  pcl::PointCloud<PointT>::Ptr cloud(new pcl::PointCloud<PointT>);
  if (pcl::io::loadPCDFile<PointT>(argv[1], *cloud) < 0) return 1;
  const float seed = std::stof(argv[2]);
  const int repeats = std::stoi(argv[3]);
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    pcl::SupervoxelClustering<PointT> sv(0.015f, seed);
    sv.setUseSingleCameraTransform(false);
    sv.setInputCloud(cloud);
    sv.setColorImportance(0.2f);
    sv.setSpatialImportance(0.4f);
    sv.setNormalImportance(1.0f);
    std::map<std::uint32_t, pcl::Supervoxel<PointT>::Ptr> clusters;
    sv.extract(clusters);
    const auto t1 = std::chrono::steady_clock::now();
    std::cout << std::chrono::duration<double, std::milli>(t1 - t0).count() << " " << clusters.size() << std::endl;
  }
  return 0;
}
