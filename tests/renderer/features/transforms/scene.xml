<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="5"/><integer name="rr_depth" value="3"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="50"/>
    <string name="fov_axis" value="y"/>
    <transform name="to_world"><lookat origin="0.3, 1.2, 2.8" target="0, 0.1, 0" up="0.15, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="160"/><integer name="height" value="120"/><rfilter type="box"/></film>
    <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
  </sensor>
  <bsdf type="twosided" id="walls"><bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.65, 0.6"/></bsdf></bsdf>
  <bsdf type="roughconductor" id="rough"><string name="material" value="none"/><string name="distribution" value="ggx"/>
    <float name="alpha" value="0.3"/><rgb name="specular_reflectance" value="0.9, 0.6, 0.3"/></bsdf>
  <bsdf type="blendbsdf" id="blend"><float name="weight" value="0.35"/>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.5, 0.8"/></bsdf>
    <bsdf type="roughconductor"><string name="material" value="none"/><string name="distribution" value="ggx"/><float name="alpha" value="0.15"/></bsdf></bsdf>
  <shape type="cube">
    <transform name="to_world"><scale x="2.5" y="1.5" z="3"/><translate y="0.5"/></transform>
    <ref id="walls"/>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><matrix value="0.6 0 0 0.2  0 0 -0.4 1.99  0 -1 0 -0.3  0 0 0 1"/></transform>
    <bsdf type="diffuse"/>
    <emitter type="area"><rgb name="radiance" value="14, 12, 10"/></emitter>
  </shape>
  <shape type="ply">
    <string name="filename" value="../meshes/sphere_le.ply"/>
    <transform name="to_world"><scale x="0.7" y="0.45" z="0.5"/><rotate x="1" y="1" z="0" angle="35"/><translate x="-1.1" y="-0.5" z="0.4"/></transform>
    <ref id="rough"/>
  </shape>
  <shape type="obj">
    <string name="filename" value="../meshes/sphere_novn.obj"/>
    <transform name="to_world"><scale value="0.5"/><translate x="0.9" y="-0.5" z="-0.6"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.3, 0.3"/></bsdf>
  </shape>
  <shape type="ply">
    <string name="filename" value="../meshes/sphere_be.ply"/>
    <transform name="to_world"><scale value="0.4"/><translate x="0.3" y="-0.6" z="1.2"/></transform>
    <ref id="blend"/>
  </shape>
  <shape type="cube">
    <transform name="to_world"><scale x="0.3" y="0.6" z="0.3"/><rotate x="0.3" y="1" z="0.2" angle="-27"/><translate x="-0.2" y="-0.4" z="-1.5"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.3, 0.8, 0.3"/></bsdf>
  </shape>
</scene>
