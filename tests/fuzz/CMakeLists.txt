# libFuzzer targets: built with -DSASL_FUZZ=ON and clang, which also builds sasl_core with
# -fsanitize=fuzzer-no-link,address,undefined (top-level CMakeLists.txt). tools/run_fuzzers.sh
# configures build-fuzz, builds these and runs each for a bounded time on a copy of corpus/<name>/.
#   fuzz_model     .saslmodel bytes -> WristModel::load_from_memory, then predict
#   fuzz_labels    labels CSV text  -> parse_labels_csv, then make_samples
#   fuzz_features  .saslfeat bytes  -> parse_features_file, then make_samples
#   fuzz_frames    a tiny video (size, preset, BGR pixels) -> the CPU extractor, frame by frame
foreach(name model labels features frames)
  add_executable(fuzz_${name} fuzz_${name}.cpp ${PROJECT_SOURCE_DIR}/tests/sanitizers/sanitizer_options.cpp)
  target_link_libraries(fuzz_${name} PRIVATE sasl_core_internals)
  target_compile_definitions(fuzz_${name} PRIVATE
    SASL_LSAN_SUPPRESSIONS="${PROJECT_SOURCE_DIR}/tests/sanitizers/lsan.supp"
    SASL_FUZZ_TINY_CASCADE="${CMAKE_CURRENT_SOURCE_DIR}/tiny_cascade.xml")
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  set_target_properties(fuzz_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
endforeach()
