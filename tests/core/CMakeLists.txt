ct2dem_add_test(NAME core_tests
  SOURCES h5_test.cc json_test.cc cli_test.cc progress_test.cc provenance_test.cc sh_basis_test.cc
          schema_test.cc vtk_io_test.cc plot_test.cc
  LIBS ct2dem_core ct2dem_vtkio ct2dem_plot
  LABELS unit)
