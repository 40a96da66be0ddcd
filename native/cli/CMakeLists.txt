# The command-line tool: the core, and the CUDA backend where the build has it (main() registers it).
add_executable(sasl main.cpp)
target_link_libraries(sasl PRIVATE sasl_core)
if(SASL_HAVE_CUDA)
  target_link_libraries(sasl PRIVATE sasl_cuda)
endif()
