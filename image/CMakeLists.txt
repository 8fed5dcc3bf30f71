# sieve_image: the images Sieve writes — one PNG encoder and the kept-patch canvas of the
# views. OpenCV (core, imgproc, imgcodecs) and sieve_common (atomic files) only.
add_library(sieve_image png.cc overlay.cc)
target_include_directories(sieve_image PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_image PUBLIC sieve_common ${OpenCV_LIBS})
