// Disk of radius R centred at (xc, yc) with a graded mesh: edge length h at the centre growing
// linearly to ratio*h at the rim (the stability study's graded case).
DefineConstant[ R = {0.3, Name "Parameters/R"}, xc = {0.5, Name "Parameters/xc"},
                yc = {0.5, Name "Parameters/yc"}, h = {0.02, Name "Parameters/h"},
                ratio = {4.0, Name "Parameters/ratio"} ];
SetFactory("OpenCASCADE");
Disk(1) = {xc, yc, 0, R};
Physical Surface("network", 1) = {1};
Field[1] = MathEval;
Field[1].F = Sprintf("%g * (1 + (%g - 1) * Sqrt((x - %g)^2 + (y - %g)^2) / %g)", h, ratio, xc, yc, R);
Background Field = 1;
Mesh.MeshSizeExtendFromBoundary = 0;
Mesh.MeshSizeFromPoints = 0;
Mesh.MeshSizeFromCurvature = 0;
Mesh.Algorithm = 6;
