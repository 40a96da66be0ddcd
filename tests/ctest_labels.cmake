# CTest labels of the C++ tests. GoogleTest discovery defines the tests when ctest runs, so this file
# is one of the directory's TEST_INCLUDE_FILES (tests/CMakeLists.txt), read after the discovered
# tests, and labels them by name:
#
#   cuda   the CUDA backend's tests (suites Cuda*, BatchCuda, Backends): the host references of its
#          kernels, SVM and face detector run everywhere; those that need a device skip without one
#   unit   every other test
#   model  tests that load the bundled models/default.saslmodel (the slowest; `ctest -LE model`
#          leaves them out)
#   slow   the exhaustive cascade-port comparisons with OpenCV (each 5 to 90 s on 2 cores)
#   real   tests that read the real signer clips (sasl_test::real_dir(), tests/cpp/test_paths.hpp)
#          where they are present, or their .y4m copies
#
# `ctest -L cuda` runs the CUDA tests; `ctest -LE "model|real|slow"` is the quick tier's C++ part
# (tools/quick_tests.sh). A test may carry several labels.
cmake_policy(SET CMP0057 NEW)  # if(... IN_LIST ...) inside ctest
set(_sasl_model_tests
  Batch.WorkersOnTheCpuGiveEachVideosOwnResultInInputOrder
  Batch.StopsWhenTheCallerSaysSo
  BatchCuda.TwoWorkersOnOneGpuGiveOneWorkersResults
  BatchedSvm.BundledDefaultModelOnARealClipMatchesLibsvm
  Timing.LeavesResultsUnchangedAndAddsUp
  Bench.ReportsEveryStageAndTheMachine
  Classifier.LibsvmClassifierIsWristModelPredict
  Classifier.CpuBackendClassifierGivesLibsvmsCells
  CudaClassifier.CellsEqualTheCpuOnRealClipFeatures
  CudaClassifier.AnalyseVideoPredictsOnTheGpu
  CpuFast.RealClipsDefaultPresetGiveThePlainPathsAnswers
  CpuFast.RealClipsModPresetGiveThePlainPathsAnswers
  CpuFast.RealClipsOrigPresetGiveThePlainPathsAnswers
  CpuFast.GeneratedClipEveryPresetGivesThePlainPathsAnswers
  CudaOutOfMemory.GpuSvmTakesFewerRowsAndAnswersTheSame
  CudaSvmHost.BundledDefaultModelEqualsLibsvm
  CudaSvmGpu.BundledDefaultModelMatchesLibsvm
  Decoder.AnalyseVideoDecodesTheSvmProbabilities
  Model.ReaderBuildsTheSvmLibsvmReads)
set(_sasl_slow_tests
  CudaFaceHostPort.GroupedFacesEqualOpenCVs
  CudaFaceHostPort.RawCandidatesEqualOpenCVs
  CudaFaceHostPort.OtherFrontalCascadesAndTheOldFormatAgree
  CascadeScan.WholeFrameHitsAreOpenCVs
  CascadeScan.LayerPartsJoinedAreTheLayersHits
  CascadeScan.RegionHitsAreTheWholeFramesHitsInTheRegion
  FaceTracker.NarrowSearchesFindTheWholeFrameSearchesFaces)
set(_sasl_real_tests
  BatchedSvm.BundledDefaultModelOnARealClipMatchesLibsvm
  Timing.LeavesResultsUnchangedAndAddsUp
  Bench.ReportsEveryStageAndTheMachine
  CudaClassifier.CellsEqualTheCpuOnRealClipFeatures
  CudaClassifier.AnalyseVideoPredictsOnTheGpu
  CpuFast.RealClipsDefaultPresetGiveThePlainPathsAnswers
  CpuFast.RealClipsModPresetGiveThePlainPathsAnswers
  CpuFast.RealClipsOrigPresetGiveThePlainPathsAnswers
  CpuFast.ThreadsBatchesAndStageImagesAgree
  CpuFast.StreamingReadsAheadAndRefusesBadFrames
  CudaEquivalence.CpuResultsDoNotDependOnStageImages
  CudaEquivalence.RealClipsEveryPreset
  CudaEquivalence.GpuFaceDetector
  CudaReference.Mog2PortMatchesOpenCvOnARealClip
  Video.StreamingAndPreloadedGiveTheSameFeatures
  FaceDetection.RealClipFaceInAtLeast95PercentOfFrames
  RealFootage.DefaultPresetLeavesMovingSkinWhereModDoesNot
  LiveSession.StallingSourceKeepsTheLatestAnswerAndStopsWithoutWaitingForIt
  LiveSession.RefusesAModelOfOtherFeatureSizes)

foreach(_sasl_test IN LISTS sasl_unit_tests_TESTS)
  if(_sasl_test MATCHES "^(Cuda[A-Za-z]*|BatchCuda|Backends)\\.")
    set(_sasl_labels cuda)
  else()
    set(_sasl_labels unit)
  endif()
  if(_sasl_test IN_LIST _sasl_model_tests)
    list(APPEND _sasl_labels model)
  endif()
  if(_sasl_test IN_LIST _sasl_slow_tests)
    list(APPEND _sasl_labels slow)
  endif()
  if(_sasl_test IN_LIST _sasl_real_tests)
    list(APPEND _sasl_labels real)
  endif()
  set_tests_properties("${_sasl_test}" PROPERTIES LABELS "${_sasl_labels}")
endforeach()
