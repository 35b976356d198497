# Runs COMMAND (a ;-list) and fails unless it exits with a non-zero status
# within WITHIN seconds and prints something matching OUTPUT_MATCH.
#   cmake -DCOMMAND="mpirun;-np;2;prog;mode" -DOUTPUT_MATCH=regex -DWITHIN=30 -P expect_failure.cmake
string(TIMESTAMP start "%s")
execute_process(COMMAND ${COMMAND} RESULT_VARIABLE code OUTPUT_VARIABLE out ERROR_VARIABLE err
                TIMEOUT ${WITHIN})
string(TIMESTAMP stop "%s")
math(EXPR seconds "${stop} - ${start}")
if(code STREQUAL "0")
  message(FATAL_ERROR "${COMMAND}: exit status 0, expected a failure\n${out}${err}")
endif()
if(NOT code MATCHES "^[0-9]+$")
  message(FATAL_ERROR "${COMMAND}: ${code} after ${seconds} s, expected to stop with an error within ${WITHIN} s\n${out}${err}")
endif()
if(NOT "${out}${err}" MATCHES "${OUTPUT_MATCH}")
  message(FATAL_ERROR "${COMMAND}: output does not match '${OUTPUT_MATCH}':\n${out}${err}")
endif()
message(STATUS "stopped with exit status ${code} after ${seconds} s")
