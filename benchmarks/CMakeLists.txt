# The Python half of the benchmark harness: the PyTorch reference against the golden fixtures, and
# report.py against a hand-written bench JSON. Debian's /usr/bin/python3 is the one with python3-torch,
# so it is preferred over whatever python3 comes first on PATH (-DPython3_EXECUTABLE=... overrides).
# Both scripts exit 77 (skipped) when what they need is not importable.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python 3 interpreter for the bench.* tests")
endif()
find_package(Python3 COMPONENTS Interpreter)

if(Python3_Interpreter_FOUND)
  add_test(NAME bench.torch_reference
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_torch_psmnet.py ${PROJECT_SOURCE_DIR}/tests/data)
  set_tests_properties(bench.torch_reference PROPERTIES LABELS bench SKIP_RETURN_CODE 77 TIMEOUT 600)
  add_test(NAME bench.report COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_report.py)
else()
  add_test(NAME bench.report COMMAND sh -c "echo 'SKIPPED: no python3 interpreter'; exit 77")
endif()
set_tests_properties(bench.report PROPERTIES LABELS bench SKIP_RETURN_CODE 77 TIMEOUT 300)
