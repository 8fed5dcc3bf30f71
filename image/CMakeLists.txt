# sieve_image: the images Sieve writes — one PNG encoder, the kept-patch canvas of the views,
# and the plots (Pareto fronts, training curves). OpenCV (core, imgproc, imgcodecs) and
# sieve_common (atomic files) only.
add_library(sieve_image png.cc overlay.cc plot.cc)
target_include_directories(sieve_image PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_image PUBLIC sieve_common ${OpenCV_LIBS})
